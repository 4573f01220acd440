"""The game of M agents (paper Sec. VII-A, its future work): one tree, agents sorted by
right of way, one layer per agent per step.

Agent 0 moves first in every step, agent M - 1 last; the order is the caller's (the
group miner's: the map's right of way, then arrival). Everything per agent is as in the
pair's game (:mod:`planner.game.game`): a path, ``(s0, v0)``, a box and a courtesy gamma.

**Reward of M agents.** Agent i's reward is ``gamma_i R_egoism(i) + (1 - gamma_i)
mean_{j != i} R_egoism(j)``: its courtesy is the mean egoism of the others, so that it
lies on the same [0, 1] scale at every M and reduces to the pair's reward at M = 2 (the
paper names the M-agent game but not its reward; the mean keeps a courteous agent's
care from growing with the number of cars around it).

**Confidence ranges** on every predicted agent: ``ranges[i]`` (a
:class:`planner.game.Ranges` about agent i, or None) weighs the nodes agent i's actions
reach, as in Algorithm 1 for two.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


from .config import PlannerConfig
from .dynamics import uniform_path
from .game import CLEARANCE_STRIDE, Agent, Ranges
from .safety import clearance
from .traffic import TrafficArrays, traffic_arrays
from ..search.tree import RANGE_SPACE_CODES

MAX_AGENTS = 4


class GroupArrays(NamedTuple):
    """The compiled M-agent game: ``path [M, 5, n]`` (uniform paths padded with their
    last sample to the longest), ``ds``, ``length``, ``vmax``, ``gamma``, ``hl``, ``hw``
    (grown half sizes), ``radius`` (bounding radii): ``[M]`` each; ``state0 [M, 2]``
    (s, v); ``clear [M, M, n]``: clearance of agent i's samples to agent j's path
    (:func:`planner.game.safety.clearance`, ``-inf`` outside the reachable window);
    ``traffic``: :class:`planner.game.TrafficArrays` with one row per agent."""

    path: np.ndarray
    ds: np.ndarray
    length: np.ndarray
    vmax: np.ndarray
    gamma: np.ndarray
    hl: np.ndarray
    hw: np.ndarray
    radius: np.ndarray
    state0: np.ndarray
    clear: np.ndarray
    traffic: TrafficArrays

    @property
    def m(self) -> int:
        return len(self.ds)


class GroupGuide(NamedTuple):
    """Ranges about every guided agent: ``mean [M, K, N, 2]``, ``inv [M, K, N, 4]``,
    ``prob [M, K]`` (0 for padding), ``guided [M]``, ``space`` (a range-space code)."""

    mean: np.ndarray
    inv: np.ndarray
    prob: np.ndarray
    guided: np.ndarray
    space: int


def group_arrays(agents: list[Agent], cfg: PlannerConfig, obstacles=None,
                 t_root: float = 0.0) -> GroupArrays:
    if not 2 <= len(agents) <= MAX_AGENTS:
        raise ValueError(f"a group game takes 2 to {MAX_AGENTS} agents, got {len(agents)}")
    paths = [uniform_path(a.path.points) for a in agents]
    n = max(p.shape[1] for p, _, _ in paths)
    m = len(agents)
    path = np.zeros((m, 5, n))
    for i, (p, _, _) in enumerate(paths):
        path[i, :, :p.shape[1]] = p
        path[i, :, p.shape[1]:] = p[:, -1:]
    ds = np.array([d for _, d, _ in paths])
    length = np.array([L for _, _, L in paths])
    margin = cfg.collision_margin_m
    hl = np.array([a.length / 2 + margin for a in agents])
    hw = np.array([a.width / 2 + margin for a in agents])
    radius = np.hypot(hl, hw)
    reach = [a.s0 + a.vmax * cfg.horizon * cfg.dt + 1.0 for a in agents]
    clear = np.full((m, m, n), -np.inf)
    for i in range(m):
        for j in range(m):
            if i != j:
                c = clearance(paths[i][0], ds[i], agents[i].s0, reach[i], paths[j][0], ds[j],
                              agents[j].s0, reach[j], CLEARANCE_STRIDE)
                clear[i, j, :len(c)] = c
    tr = traffic_arrays(obstacles, [(p, d) for p, d, _ in paths], [a.s0 for a in agents],
                        [a.vmax for a in agents], list(radius), cfg, t_root)
    return GroupArrays(np.ascontiguousarray(path), ds, length,
                       np.array([a.vmax for a in agents], float),
                       np.array([a.gamma for a in agents], float), hl, hw, radius,
                       np.array([[a.s0, a.v0] for a in agents], float), clear, tr)


def group_guide(ranges: list[Ranges | None] | None, m: int, cfg: PlannerConfig) -> GroupGuide:
    """The compiled ranges of agents ``0..m-1`` (``ranges[i]`` None: agent i unguided)."""
    ranges = list(ranges or [None] * m)
    if len(ranges) != m:
        raise ValueError(f"{m} agents need {m} range entries, got {len(ranges)}")
    k = max([r.k for r in ranges if r is not None] + [1])
    mean = np.zeros((m, k, cfg.horizon, 2))
    inv = np.zeros((m, k, cfg.horizon, 4))
    prob = np.zeros((m, k))
    guided = np.zeros(m, np.bool_)
    for i, r in enumerate(ranges):
        if r is None or not r.k:
            continue
        if r.space != cfg.range_space:
            raise ValueError("every agent's ranges must be in the planner's range space")
        mean[i, :r.k], inv[i, :r.k], prob[i, :r.k] = r.mean, r.inv, r.probs
        guided[i] = True
    return GroupGuide(mean, inv, prob, guided, RANGE_SPACE_CODES[cfg.range_space])


def rewards(eg: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """``[..., M]`` rewards from egoism ``eg [..., M]`` (see the module docstring)."""
    m = eg.shape[-1]
    others = (eg.sum(-1, keepdims=True) - eg) / (m - 1)
    return gamma * eg + (1 - gamma) * others
