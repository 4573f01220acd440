"""Planning API: run the compiled tree search, extract and evaluate the joint plan.

**Extraction** (per layer, from the root): among the live children holding at least
``min_visit_share`` of the parent's visits, the one with the highest unbiased mean reward
``Q/C`` of the mover; if none holds that share, the most visited child. A child's mean
over a handful of visits is noise (children outside the confidence ranges are visited
rarely by design), so the share rule keeps the plan on well-visited nodes. Below the
deepest node reached this way the plan is completed with that node's best safe roll-out
(by the ego's reward), so a full N-step joint plan is always returned. A plan that is
unsafe when re-simulated (or a dead root: no safe joint plan exists) is replaced by the
strongest braking plan for both agents, flagged ``safe = False``.

**Budget**: ``iterations`` (deterministic for a seed) or ``time_budget_s`` (anytime: the
search runs in chunks of ``chunk`` iterations until the time is up).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from data.errors import DataError

from .config import PlannerConfig
from .dynamics import pose
from .game import GameArrays, Ranges
from .kernel import N_PARAMS, make_tree, play
from .tree import run

RANGE_CODES = {"sv": 0.0, "xy": 1.0}


def params(cfg: PlannerConfig, space: str, guided: int = 1) -> np.ndarray:
    r = cfg.reward
    p = np.zeros(N_PARAMS)
    p[:] = [cfg.dt, cfg.c, cfg.rho, cfg.j_comf, r.alpha, r.beta, r.theta[0], r.theta[1],
            cfg.reward_scale, cfg.substeps, RANGE_CODES[space], cfg.horizon, guided]
    return p


def full_mask(cfg: PlannerConfig) -> np.ndarray:
    return np.ones((2, cfg.horizon, cfg.n_actions), np.bool_)


def candidates(cfg: PlannerConfig, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll-out candidate lists: ``cand [2, N, A + 1, A]`` action indices and their counts
    ``[2, N, A + 1]``, per agent, step and previous action index + 1 (0: none). A list
    holds the allowed actions within ``j_comf`` of the previous one, or every allowed
    action where none is."""
    acts = np.asarray(cfg.actions, dtype=float)
    a = cfg.n_actions
    cand = np.zeros((2, cfg.horizon, a + 1, a), np.int64)
    count = np.zeros((2, cfg.horizon, a + 1), np.int64)
    for agent in range(2):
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


@dataclass
class Tree:
    arrays: dict
    iterations: int
    wall_s: float

    @property
    def nodes(self) -> int:
        return int(self.arrays["count"][0])

    @property
    def max_depth(self) -> int:
        return int(self.arrays["depth"][:self.nodes].max())


def search(g: GameArrays, ranges: Ranges | None, cfg: PlannerConfig, iterations: int | None,
           seed: int, allowed: np.ndarray | None = None, time_budget_s: float | None = None,
           chunk: int = 2000, last_actions=(-1, -1)) -> Tree:
    """Builds the tree; exactly one of ``iterations`` / ``time_budget_s`` is needed.
    ``last_actions``: the agents' previous action indices for the jerk limit (-1: none)."""
    if (iterations is None) == (time_budget_s is None):
        raise DataError("give exactly one of iterations or time_budget_s")
    if iterations is not None and iterations < 1:
        raise DataError("iterations must be >= 1")
    rng = ranges if ranges is not None else Ranges.empty(cfg.horizon, cfg.range_space)
    allowed = full_mask(cfg) if allowed is None else allowed
    counts = np.array([allowed[d % 2, d // 2].sum() for d in range(2 * cfg.horizon)] + [0],
                      np.int32)
    cap = (iterations if iterations is not None else 400_000) + 2
    t = make_tree(cap, cfg.n_actions, cfg.horizon)
    t["state"][0] = g.state0
    t["last"][0] = last_actions
    t["count"][0] = 1
    P = params(cfg, rng.space, rng.agent)
    actions = np.asarray(cfg.actions, dtype=np.float64)
    args = (t["parent"], t["depth"], t["act"], t["child"], t["ntried"], t["nlive"],
            t["dead"], t["visits"], t["own"], t["q"], t["qs"], t["state"], t["last"],
            t["acc"], t["mode"], t["wconf"], t["best_q"], t["best_seq"], t["count"],
            g.path_e, g.path_o, g.dims, g.vmax, g.gamma, actions, allowed, counts,
            *candidates(cfg, allowed),
            np.ascontiguousarray(rng.mean, dtype=np.float64),
            np.ascontiguousarray(rng.inv, dtype=np.float64),
            np.ascontiguousarray(rng.probs, dtype=np.float64), P)
    t0 = time.perf_counter()
    if iterations is not None:
        run(iterations, *args, seed)
    else:
        first = True
        while time.perf_counter() - t0 < time_budget_s and t["count"][0] + chunk < cap:
            run(chunk, *args, seed if first else -1)
            first = False
            if t["dead"][0]:
                break
    return Tree(t, int(t["count"][1]), time.perf_counter() - t0)


def extract(tree: Tree, cfg: PlannerConfig):
    """``(ego action indices [N], opponent action indices [N], visits_by_layer)``."""
    a = tree.arrays
    seq = np.full((2, cfg.horizon), -1, np.int64)
    layers = []
    node = 0
    for d in range(2 * cfg.horizon):
        kids = [c for c in a["child"][node] if c >= 0 and not a["dead"][c]]
        if not kids:
            break
        visits = np.array([a["visits"][c] for c in kids])
        who = d % 2
        ok = [c for c, v in zip(kids, visits) if v >= cfg.min_visit_share * a["visits"][node]
              and v > 0]
        if ok:
            pick = max(ok, key=lambda c: a["q"][c, who] / a["visits"][c])
        else:
            pick = kids[int(np.argmax(visits))]
        others = [v for c, v in zip(kids, visits) if c != pick]
        layers.append([int(a["visits"][pick]), int(max(others)) if others else 0])
        seq[who, d // 2] = a["act"][pick]
        node = pick
    if a["best_q"][node] >= 0:
        best = a["best_seq"][node]
        seq = np.where(seq < 0, best, seq)
    return seq[0], seq[1], layers


def simulate(g: GameArrays, cfg: PlannerConfig, ego_idx, opp_idx):
    """Re-simulates a joint plan: ``(safe, states [N + 1, 4], R_ego, R_opp)`` with ``R``
    each agent's reward ``gamma R_egoism(self) + (1 - gamma) R_egoism(other)``."""
    acts = np.asarray(cfg.actions, dtype=np.float64)
    states = np.zeros((cfg.horizon + 1, 4))
    safe, fe, fo = play(g.path_e, g.path_o, g.dims, g.vmax, g.state0,
                        acts[np.asarray(ego_idx)], acts[np.asarray(opp_idx)],
                        params(cfg, cfg.range_space), states)
    ge, go = g.gamma
    return safe, states, ge * fe + (1 - ge) * fo, go * fo + (1 - go) * fe


def positions(g: GameArrays, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``[N + 1, 2]`` of ego and opponent along a state sequence."""
    pe = np.array([pose(g.path_e, g.dims[0], s)[:2] for s in states[:, 0]])
    po = np.array([pose(g.path_o, g.dims[1], s)[:2] for s in states[:, 2]])
    return pe, po
