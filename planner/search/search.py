"""Running the compiled search from Python: settings, heuristic and budget.

**Budget**: ``iterations`` (deterministic for a seed) or ``time_budget_s`` (anytime: the
search runs in chunks of ``chunk`` iterations until the time is up). Each tree owns its
generator (:mod:`planner.search.rng`), seeded from ``seed``, so a seed gives the same tree.

Plan extraction and re-simulation are in :mod:`planner.search.extraction`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np

from ..game.config import MAX_ITERATIONS, PlannerConfig
from ..game.game import GameArrays, rewards
from ..game.safety import start_limit
from ..game.ranges import Ranges
from .mcts import run
from .tree import (RANGE_SPACE_CODES, GuideArrays, SearchParams, TreeArrays, make_tree, make_work,
                   uct_table)

Heuristic = Ranges | Sequence[Ranges | None] | None  # one agent's ranges, or one per agent


def full_mask(cfg: PlannerConfig, agents: int = 2) -> np.ndarray:
    return np.ones((agents, cfg.horizon, cfg.n_actions), np.bool_)


def candidates(cfg: PlannerConfig, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll-out candidate lists: ``cand [M, N, A + 1, A]`` action indices and their counts
    ``[M, N, A + 1]``, per agent (``allowed [M, N, A]``; M = 2 in the pair's game), step
    and previous action index + 1 (0: none). A list
    holds the allowed actions within ``j_comf`` of the previous one, or every allowed
    action where none is."""
    acts = np.asarray(cfg.actions, dtype=float)
    a = cfg.n_actions
    m = allowed.shape[0]
    cand = np.zeros((m, cfg.horizon, a + 1, a), np.int64)
    count = np.zeros((m, cfg.horizon, a + 1), np.int64)
    for agent in range(m):
        for t in range(cfg.horizon):
            for prev in range(-1, a):
                ok = allowed[agent, t].copy()
                if prev >= 0:
                    ok &= np.abs(acts - acts[prev]) <= cfg.j_comf + 1e-9
                if not ok.any():
                    ok = allowed[agent, t]
                idx = np.flatnonzero(ok)
                cand[agent, t, prev + 1, :len(idx)] = idx
                count[agent, t, prev + 1] = len(idx)
    return cand, count


def search_params(cfg: PlannerConfig, allowed: np.ndarray | None = None,
                  agents: int = 2) -> SearchParams:
    """The compiled search's settings for ``cfg`` (``allowed [M, N, A]``: default all of
    ``agents`` agents' actions, built once per configuration: the kernels only read
    them)."""
    if allowed is None:
        return _default_params(cfg, agents)
    return _params(cfg, np.ascontiguousarray(allowed, np.bool_))


@lru_cache(maxsize=16)
def _default_params(cfg: PlannerConfig, agents: int) -> SearchParams:
    return _params(cfg, full_mask(cfg, agents))


def _params(cfg: PlannerConfig, allowed: np.ndarray) -> SearchParams:
    r = cfg.reward
    acts = np.asarray(cfg.actions, dtype=np.float64)
    m = allowed.shape[0]  # agents, one layer each per step
    counts = np.array([allowed[d % m, d // m].sum() for d in range(m * cfg.horizon)] + [0],
                      np.int32)
    cand, ncand = candidates(cfg, allowed)
    return SearchParams(float(cfg.dt), float(cfg.c), float(cfg.rho), float(r.alpha),
                        float(r.beta), float(cfg.reward_scale),
                        int(cfg.substeps), int(cfg.horizon), acts,
                        r.theta[0] * np.exp(-r.alpha * acts ** 2),
                        r.progress_weights(cfg.horizon), allowed, counts, cand, ncand,
                        uct_table(), tuple(range(m)))


def guide_arrays(ranges: Heuristic, m: int, cfg: PlannerConfig) -> GuideArrays:
    """The compiled ranges of an ``m``-agent game: ``ranges`` None (no heuristic), one
    :class:`planner.game.Ranges` (about its ``agent``), or one entry per agent (None:
    that agent unguided)."""
    per = _per_agent(ranges, m)
    k = max([r.k for r in per if r is not None] + [1])
    mean = np.zeros((m, k, cfg.horizon, 2))
    inv = np.zeros((m, k, cfg.horizon, 4))
    prob = np.zeros((m, k))
    guided = np.zeros(m, np.bool_)
    for i, r in enumerate(per):
        if r is None or not r.k:
            continue
        if r.space != cfg.range_space:
            raise ValueError("every agent's ranges must be in the planner's range space")
        mean[i, :r.k], inv[i, :r.k], prob[i, :r.k] = r.mean, r.inv, r.probs
        guided[i] = True
    return GuideArrays(mean, inv, prob, guided, RANGE_SPACE_CODES[cfg.range_space])


def _per_agent(ranges: Heuristic, m: int) -> list:
    if ranges is None:
        return [None] * m
    if isinstance(ranges, Ranges):
        if not 0 <= ranges.agent < m:
            raise ValueError(f"ranges about agent {ranges.agent} in a game of {m}")
        return [ranges if i == ranges.agent else None for i in range(m)]
    per = list(ranges)
    if len(per) != m:
        raise ValueError(f"{m} agents need {m} range entries, got {len(per)}")
    return per


@dataclass
class Tree:
    """A searched tree: its node arrays, the iterations run, the search's wall time and
    the game's gammas (each agent's mean reward is a gamma mix of the egoism sums)."""

    arrays: TreeArrays
    iterations: int
    wall_s: float
    gamma: tuple

    @property
    def m(self) -> int:
        return self.arrays.m

    @property
    def nodes(self) -> int:
        return int(self.arrays.count[0])

    @property
    def max_depth(self) -> int:
        return int(self.arrays.depth[:self.nodes].max())

    def q(self, nodes=slice(None)) -> np.ndarray:
        """``[n, M]`` summed (unweighted) rewards of every agent at ``nodes``."""
        return rewards(self.arrays.eg[nodes], self.gamma)


def search(g: GameArrays, ranges: Heuristic, cfg: PlannerConfig, iterations: int | None,
           seed: int, allowed: np.ndarray | None = None, *, time_budget_s: float | None = None,
           chunk: int = 2000, last_actions=None) -> Tree:
    """Builds the tree of the game ``g``; exactly one of ``iterations`` /
    ``time_budget_s`` is needed. ``ranges``: see :func:`guide_arrays`; ``last_actions``:
    the agents' previous action indices for the jerk limit (-1 or None: none)."""
    if (iterations is None) == (time_budget_s is None):
        raise ValueError("give exactly one of iterations or time_budget_s")
    if iterations is not None and not 1 <= iterations <= MAX_ITERATIONS:
        raise ValueError(f"iterations must be 1 to {MAX_ITERATIONS:,} (a tree's arrays take "
                        f"about 220 bytes an iteration), got {iterations:,}")
    p = search_params(cfg, allowed, g.m)
    guide = guide_arrays(ranges, g.m, cfg)
    cap = (iterations if iterations is not None else 400_000) + 2
    T = make_tree(cap, g.m, cfg.n_actions, cfg.horizon, seed)
    W = make_work(g.m, cfg.horizon)
    T.state[0] = g.state0
    T.limit[0] = [start_limit(g, i) for i in range(g.m)]
    T.last[0] = -1 if last_actions is None else last_actions
    T.count[0] = 1
    T.half[0] = (iterations or 0) // 2
    t0 = time.perf_counter()
    if iterations is not None:
        run(iterations, T, W, g, guide, p)
    else:
        while time.perf_counter() - t0 < time_budget_s and T.count[0] + chunk < cap:
            run(chunk, T, W, g, guide, p)
            if T.dead[0]:
                break
    return Tree(T, int(T.count[1]), time.perf_counter() - t0, tuple(float(x) for x in g.gamma))
