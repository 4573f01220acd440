"""The two-agent game on reference paths, and confidence ranges from a prediction.

Agent 0 is the ego (the leader: it moves first in every step of the tree), agent 1 the
opponent. Each has a path, a longitudinal state ``(s0, v0)`` with ``v0`` clipped into
``[0, vmax]``, a box size and its courtesy ``gamma``.

**Confidence ranges** (paper Sec. III-A) ``G_t^i = {x : (x - y_t^i)^T Sigma_t^i^-1
(x - y_t^i) <= rho}`` are built at the planner's steps ``t = 1..N`` from the prediction
resampled to the planning grid, in one of two spaces (``PlannerConfig.range_space``):

* ``"xy"``: the opponent's world position against the mode point and its covariance;
* ``"sv"``: the opponent's (s, v) along its path. ``s_t^i`` is the mode point projected
  on the path and ``v_t^i = ds^i/dt`` at the step's *end*, like the end-of-step speed a
  tree node holds: the slope at ``t`` of a quadratic least-squares fit to the mode's arc
  length at the prediction's own samples (0.1 s for the shipped predictors; projected on
  the path, the current s at t = 0) within one planning step either side of ``t``
  (:func:`_end_speeds`). That is exact for constant acceleration, and with the noisy
  ground truth's independent 0.4 m per sample its noise is about 0.4 m/s, against 1.1 m/s
  for the step-average speed ``(s_t - s_{t-1}) / dt``, which would also centre every
  range on the speed half a step earlier: on the noise-free recorded futures of the
  first 16 mined FT validation pairs, the first acceleration level the centre implies is
  the recorded one in 13 of 16 with the end speed, in 5 of 16 with the average, which is
  one level closer to 0 in the other 11 (tested). With
  ``sigma_t^2 = tau_t^T Sigma_t^i tau_t`` (variance along the path tangent ``tau_t``) and
  independent steps, ``Var s = sigma_t^2``, ``Cov(s, v) = sigma_t^2 / dt``,
  ``Var v = (sigma_t^2 + sigma_{t-1}^2) / dt^2 + V_FLOOR`` (``sigma_0 = 0``; the floor of
  (0.25 m/s)^2 keeps the first step's range from being degenerate).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from data.prediction import Prediction
from data.refpath import ReferencePath

from .config import PlannerConfig
from .dynamics import uniform_path
from .safety import clearance
from .traffic import TrafficArrays, traffic_arrays

V_FLOOR = 0.25 ** 2


@dataclass(frozen=True)
class Agent:
    path: ReferencePath
    s0: float
    v0: float
    length: float
    width: float
    gamma: float
    vmax: float

    def __post_init__(self) -> None:
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if not (self.length > 0 and self.width > 0 and self.vmax > 0):
            raise ValueError("agent length, width and vmax must be positive")
        if not 0 <= self.s0 <= self.path.length:
            raise ValueError(f"s0 = {self.s0:.2f} is off the path (length {self.path.length:.2f})")
        object.__setattr__(self, "v0", float(np.clip(self.v0, 0.0, self.vmax)))


@dataclass(frozen=True)
class Ranges:
    """``mean [K, N, 2]``, ``inv [K, N, 4]`` (flat inverse covariances), ``probs [K]``, about
    agent ``agent`` (1: the opponent; 0: the ego, for the opponent's own planner)."""

    mean: np.ndarray
    inv: np.ndarray
    probs: np.ndarray
    space: str
    agent: int = 1

    @classmethod
    def empty(cls, horizon: int, space: str = "sv") -> "Ranges":
        return cls(np.zeros((0, horizon, 2)), np.zeros((0, horizon, 4)), np.zeros(0), space)

    @property
    def k(self) -> int:
        return len(self.probs)


def _inv_flat(cov: np.ndarray) -> np.ndarray:
    return np.linalg.inv(cov).reshape(*cov.shape[:-2], 4)


def ranges_from_prediction(pred: Prediction, opponent: Agent, cfg: PlannerConfig,
                           agent: int = 1) -> Ranges:
    """The prediction's confidence ranges on the planner's grid, in ``cfg.range_space``;
    ``opponent`` is the predicted agent (index ``agent`` in the game)."""
    p = pred.resample(cfg.dt, cfg.horizon)
    if cfg.range_space == "xy":
        return Ranges(p.modes.copy(), _inv_flat(p.covs), p.probs.copy(), "xy", agent)
    path = opponent.path
    k, n = p.modes.shape[:2]
    mean = np.zeros((k, n, 2))
    cov = np.zeros((k, n, 2, 2))
    s_prev, var_prev = np.full(k, opponent.s0), np.zeros(k)
    for t in range(n):  # step by step: each step's hint is the previous projection
        s, _ = path.project(p.modes[:, t], s_hint=s_prev + opponent.v0 * cfg.dt,
                            window_m=15.0)
        h = path.heading(s)
        tau = np.stack([np.cos(h), np.sin(h)], axis=-1)
        var = np.einsum("ki,kij,kj->k", tau, p.covs[:, t], tau)
        mean[:, t, 0] = s
        cov[:, t] = np.stack([np.stack([var, var / cfg.dt], -1),
                              np.stack([var / cfg.dt,
                                        (var + var_prev) / cfg.dt ** 2 + V_FLOOR], -1)], -2)
        s_prev, var_prev = s, var
    mean[:, :, 1] = _end_speeds(pred, opponent, cfg.dt, mean[:, :, 0], cfg.dt)
    return Ranges(mean, _inv_flat(cov), p.probs.copy(), "sv", agent)


def _end_speeds(pred: Prediction, opponent: Agent, grid_dt: float, grid_s: np.ndarray,
                half_window: float) -> np.ndarray:
    """``ds/dt [K, N]`` of every mode at the grid times ``grid_dt * (1..N)``: the
    prediction's own samples projected on the path (hints from the grid's projections
    ``grid_s [K, N]``), ``s0`` prepended at t = 0, each speed the slope at the grid time
    of the quadratic least-squares fit to the samples within ``half_window`` s of it (the
    3 nearest if fewer)."""
    times = pred.dt * np.arange(pred.steps + 1)
    grid_t = grid_dt * np.arange(1, grid_s.shape[1] + 1)
    hint = np.stack([np.interp(times[1:], np.r_[0.0, grid_t], np.r_[opponent.s0, g])
                     for g in grid_s])
    s, _ = opponent.path.project(pred.modes, s_hint=hint, window_m=15.0)
    s = np.concatenate([np.full((pred.k, 1), opponent.s0), s], axis=1)
    return s @ _slope_weights(pred.dt, pred.steps, grid_dt, len(grid_t), half_window).T


@lru_cache(maxsize=16)
def _slope_weights(dt: float, steps: int, grid_dt: float, n: int,
                   half_window: float) -> np.ndarray:
    """``W [n, steps + 1]`` (read-only, cached: the same for every call of a loop):
    ``W @ s`` is the slope at each grid time ``grid_dt * (1..n)`` of the local quadratic
    (a line if only 2 samples) least-squares fit to ``s`` sampled at ``dt * (0..steps)``."""
    times, at = dt * np.arange(steps + 1), grid_dt * np.arange(1, n + 1)
    w = np.zeros((len(at), len(times)))
    for k, t in enumerate(at):
        near = np.flatnonzero(np.abs(times - t) <= half_window + 1e-9)
        if len(near) < 3:
            near = np.sort(np.argsort(np.abs(times - t), kind="stable")[:3])
        tau = times[near] - t
        vander = np.stack([np.ones_like(tau), tau, tau ** 2][:min(3, len(near))], axis=1)
        w[k, near] = np.linalg.pinv(vander)[1]
    w.flags.writeable = False
    return w


class GameArrays(NamedTuple):
    """The compiled game (what :mod:`planner.search.mcts` and :mod:`planner.game.safety` read).

    ``path_e [5, n_e]`` / ``path_o [5, n_o]``: the paths resampled every ``ds_e`` /
    ``ds_o`` m (x, y, heading, cos, sin; :func:`planner.game.uniform_path`), of arc
    lengths ``len_e`` / ``len_o``; ``clear_e [n_e]`` / ``clear_o [n_o]``: lower bounds on
    each path sample's distance to the other path inside the game's reachable window
    (:func:`planner.game.safety.clearance`); ``hl_*``/``hw_*``: half length and width of each
    box grown by the collision margin, ``r_e``/``r_o`` their bounding-circle radii and
    ``r_sum`` the sum; ``state0 [4]``: (sE, vE, sO, vO); ``vmax_*`` speed limits;
    ``gamma_*`` the agents' courtesy; ``traffic``: the non-reactive vehicles both agents'
    safety checks include (:mod:`planner.game.traffic`; none by default).
    """

    path_e: np.ndarray
    path_o: np.ndarray
    clear_e: np.ndarray
    clear_o: np.ndarray
    ds_e: float
    ds_o: float
    len_e: float
    len_o: float
    hl_e: float
    hw_e: float
    hl_o: float
    hw_o: float
    r_e: float
    r_o: float
    r_sum: float
    state0: np.ndarray
    vmax_e: float
    vmax_o: float
    gamma_e: float
    gamma_o: float
    traffic: TrafficArrays

    def path(self, agent: int) -> tuple[np.ndarray, float]:
        """``(path [5, n], ds)`` of agent 0 (ego) or 1 (opponent)."""
        return (self.path_e, self.ds_e) if agent == 0 else (self.path_o, self.ds_o)

    @property
    def gamma(self) -> tuple[float, float]:
        return self.gamma_e, self.gamma_o

    @property
    def vmax(self) -> tuple[float, float]:
        return self.vmax_e, self.vmax_o


CLEARANCE_STRIDE = 8  # clearance scans the other path every 2 m (8 samples of 0.25 m)


def game_arrays(ego: Agent, opponent: Agent, cfg: PlannerConfig, obstacles=None,
                t_root: float = 0.0) -> GameArrays:
    """The compiled game of two agents; ``obstacles``: :class:`data.traffic.Obstacle`
    s both agents' checks include, on a clock whose time at the root is ``t_root``."""
    pe, dse, le = uniform_path(ego.path.points)
    po, dso, lo = uniform_path(opponent.path.points)
    pe, po = np.ascontiguousarray(pe), np.ascontiguousarray(po)
    m = cfg.collision_margin_m
    hl_e, hw_e = ego.length / 2 + m, ego.width / 2 + m
    hl_o, hw_o = opponent.length / 2 + m, opponent.width / 2 + m
    horizon_s = cfg.horizon * cfg.dt
    reach_e, reach_o = ego.vmax * horizon_s + 1.0, opponent.vmax * horizon_s + 1.0
    clear_e = clearance(pe, dse, ego.s0, ego.s0 + reach_e, po, dso, opponent.s0,
                        opponent.s0 + reach_o, CLEARANCE_STRIDE)
    clear_o = clearance(po, dso, opponent.s0, opponent.s0 + reach_o, pe, dse, ego.s0,
                        ego.s0 + reach_e, CLEARANCE_STRIDE)
    r_e, r_o = float(np.hypot(hl_e, hw_e)), float(np.hypot(hl_o, hw_o))
    tr = traffic_arrays(obstacles, ((pe, dse), (po, dso)), (ego.s0, opponent.s0),
                        (ego.vmax, opponent.vmax), (r_e, r_o), cfg, t_root)
    return GameArrays(pe, po, clear_e, clear_o, float(dse), float(dso), float(le), float(lo),
                      hl_e, hw_e, hl_o, hw_o, r_e, r_o, r_e + r_o,
                      np.array([ego.s0, ego.v0, opponent.s0, opponent.v0], dtype=np.float64),
                      float(ego.vmax), float(opponent.vmax), float(ego.gamma),
                      float(opponent.gamma), tr)
