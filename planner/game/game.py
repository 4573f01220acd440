"""The game of M agents on reference paths (paper Sec. II; Sec. VII-A names M > 2 as
future work): one tree, agents in right-of-way order, one layer per agent per step.

Agent 0 moves first in every step, agent M - 1 last. In the paper's game M = 2: agent 0
is the ego (the leader), agent 1 the opponent; with more, the order is the caller's (the
group miner's: the map's right of way, then arrival). Each agent has a path, a
longitudinal state ``(s0, v0)`` with ``v0`` clipped into ``[0, vmax]``, a box size and
its courtesy ``gamma``; an agent that owes a stop at a stop line has its ``stop_s``
(the arc length of its centre when its front reaches the line; the stop rule is
:mod:`planner.game.safety`'s).

**Reward of M agents.** Agent i's reward is ``gamma_i R_egoism(i) + (1 - gamma_i)
mean_{j != i} R_egoism(j)``: its courtesy is the mean egoism of the others, so that it
lies on the same [0, 1] scale at every M and is the paper's ``gamma R_egoism(self) + (1
- gamma) R_egoism(other)`` at M = 2 (the paper names the M-agent game but not its
reward; the mean keeps a courteous agent's care from growing with the number of cars
around it).

Confidence ranges about any agent: :mod:`planner.game.ranges`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from data.refpath import ReferencePath
from data.rules import STOP_DECEL_MPS2

from .config import PlannerConfig
from .curves import speed_envelope
from .dynamics import uniform_path
from .safety import clearance
from .traffic import TrafficArrays, traffic_arrays

MAX_AGENTS = 4
CLEARANCE_STRIDE = 8  # clearance scans the other path every 2 m (8 samples of 0.25 m)


@dataclass(frozen=True)
class Agent:
    path: ReferencePath
    s0: float
    v0: float
    length: float
    width: float
    gamma: float
    vmax: float
    stop_s: float = math.inf

    def __post_init__(self) -> None:
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if not (self.length > 0 and self.width > 0 and self.vmax > 0):
            raise ValueError("agent length, width and vmax must be positive")
        if not 0 <= self.s0 <= self.path.length:
            raise ValueError(f"s0 = {self.s0:.2f} is off the path (length {self.path.length:.2f})")
        if not self.stop_s >= self.s0:
            raise ValueError(f"stop_s = {self.stop_s:.2f} is behind s0 = {self.s0:.2f}: a "
                             "stop already passed is owed no more")
        object.__setattr__(self, "v0", float(np.clip(self.v0, 0.0, self.vmax)))


class GameArrays(NamedTuple):
    """The compiled game (what :mod:`planner.search.mcts` and :mod:`planner.game.safety`
    read): ``path [M, 5, n]`` (uniform paths: x, y, heading, cos, sin every ``ds[i]`` m,
    :func:`planner.game.uniform_path`, padded with their last sample to the longest),
    ``ds``, ``length`` (arc lengths), ``vmax``, ``gamma``, ``hl``, ``hw`` (half length and
    width of each box grown by the collision margin), ``radius`` (their bounding-circle
    radii), ``stop`` (each agent's owed stop point, ``inf``: none): ``[M]`` each;
    ``state0 [M, 2]`` (s, v); ``clear [M, M, n]``: lower bounds on
    the distance of agent i's samples to agent j's path inside the game's reachable
    windows (:func:`planner.game.safety.clearance`, ``-inf`` outside); ``traffic``: the
    non-reactive vehicles every agent's safety check includes
    (:mod:`planner.game.traffic`; none by default); ``envelope [M, n]``: each agent's
    speed envelope at its samples (:mod:`planner.game.curves`), ``vfloor [M]`` its
    least value and ``ahead [M, n]`` its least value within one step's reach of each
    sample (a step no faster than these needs no sub-step look-ups)."""

    path: np.ndarray
    ds: np.ndarray
    length: np.ndarray
    vmax: np.ndarray
    gamma: np.ndarray
    hl: np.ndarray
    hw: np.ndarray
    radius: np.ndarray
    stop: np.ndarray
    state0: np.ndarray
    clear: np.ndarray
    traffic: TrafficArrays
    envelope: np.ndarray
    vfloor: np.ndarray
    ahead: np.ndarray

    @property
    def m(self) -> int:
        return len(self.ds)

    def path_of(self, i: int) -> tuple[np.ndarray, float]:
        """``(path [5, n], ds)`` of agent i."""
        return self.path[i], float(self.ds[i])


def game_arrays(agents: Sequence[Agent], cfg: PlannerConfig, obstacles=None,
                t_root: float = 0.0) -> GameArrays:
    """The compiled game of ``agents`` (right-of-way order); ``obstacles``:
    :class:`data.traffic.Obstacle` s every agent's checks include, on a clock whose time
    at the root is ``t_root``."""
    agents = list(agents)
    if not 2 <= len(agents) <= MAX_AGENTS:
        raise ValueError(f"a game takes 2 to {MAX_AGENTS} agents, got {len(agents)}")
    paths = [uniform_path(a.path.points) for a in agents]
    n = max(p.shape[1] for p, _, _ in paths)
    m = len(agents)
    path = np.zeros((m, 5, n))
    for i, (p, _, _) in enumerate(paths):
        path[i, :, :p.shape[1]] = p
        path[i, :, p.shape[1]:] = p[:, -1:]
    margin = cfg.collision_margin_m
    hl = np.array([a.length / 2 + margin for a in agents])
    hw = np.array([a.width / 2 + margin for a in agents])
    radius = np.hypot(hl, hw)
    ds = np.array([d for _, d, _ in paths])
    tr = traffic_arrays(obstacles, [(p, d) for p, d, _ in paths], [a.s0 for a in agents],
                        [a.vmax for a in agents], list(radius), cfg, t_root)
    env = _envelopes(agents, ds, [p.shape[1] for p, _, _ in paths], n, cfg)
    return GameArrays(np.ascontiguousarray(path), ds, np.array([L for _, _, L in paths]),
                      np.array([a.vmax for a in agents], float),
                      np.array([a.gamma for a in agents], float), hl, hw, radius,
                      np.array([a.stop_s for a in agents], float),
                      np.array([[a.s0, a.v0] for a in agents], float),
                      _clearances(agents, paths, ds, cfg, n), tr, env, env.min(axis=1),
                      _ahead(env, ds, [a.vmax for a in agents], cfg))


def _ahead(env: np.ndarray, ds, vmax, cfg: PlannerConfig) -> np.ndarray:
    """``[M, n]``: the least envelope over the samples one step can reach from each
    (``vmax dt + max(a) dt^2 / 2`` m ahead, and the sample itself)."""
    out = env.copy()
    top = max(max(cfg.actions), 0.0)
    for i in range(len(env)):
        reach = int(np.ceil((vmax[i] * cfg.dt + 0.5 * top * cfg.dt ** 2) / ds[i])) + 1
        for o in range(1, min(reach, env.shape[1] - 1) + 1):
            np.minimum(out[i, :-o], env[i, o:], out=out[i, :-o])
    return out


def _envelopes(agents, ds, counts, n: int, cfg: PlannerConfig) -> np.ndarray:
    """``[M, n]``: each agent's speed envelope on its ``counts[i]`` uniform samples
    (padded with its last value; :mod:`planner.game.curves`)."""
    env = np.zeros((len(agents), n))
    for i, a in enumerate(agents):
        grid = np.arange(counts[i]) * ds[i]
        e = speed_envelope(a.path.curvature(grid), ds[i], a.vmax, cfg.lateral_accel_mps2,
                           STOP_DECEL_MPS2, a.s0, a.v0)
        env[i, :len(e)] = e
        env[i, len(e):] = e[-1]
    return env


def _clearances(agents, paths, ds, cfg: PlannerConfig, n: int) -> np.ndarray:
    """``clear [M, M, n]`` (see :class:`GameArrays`)."""
    m = len(agents)
    reach = [a.s0 + (a.vmax * (cfg.horizon * cfg.dt) + 1.0) for a in agents]
    clear = np.full((m, m, n), -np.inf)
    for i in range(m):
        for j in range(m):
            if i != j:
                c = clearance((paths[i][0], ds[i], agents[i].s0, reach[i]),
                              (paths[j][0], ds[j], agents[j].s0, reach[j]), CLEARANCE_STRIDE)
                clear[i, j, :len(c)] = c
    return clear


def rewards(eg: np.ndarray, gamma) -> np.ndarray:
    """``[..., M]`` rewards from egoism ``eg [..., M]`` (see the module docstring; the
    others' egoism summed one by one, as the compiled search does, so that at M = 2 it is
    exactly the other's)."""
    eg = np.asarray(eg, dtype=float)
    m = eg.shape[-1]
    others = np.stack([sum(eg[..., j] for j in range(m) if j != i) for i in range(m)], -1)
    return np.asarray(gamma, float) * eg + (1 - np.asarray(gamma, float)) * (others / (m - 1))
