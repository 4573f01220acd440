"""Confidence ranges from a prediction (paper Sec. III-A).

``G_t^i = {x : (x - y_t^i)^T Sigma_t^i^-1 (x - y_t^i) <= rho}`` are built at the planner's steps ``t = 1..N`` from the prediction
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
  range on the speed half a step earlier (measured in the design notes; tested). With
  ``sigma_t^2 = tau_t^T Sigma_t^i tau_t`` (variance along the path tangent ``tau_t``) and
  independent steps, ``Var s = sigma_t^2``, ``Cov(s, v) = sigma_t^2 / dt``,
  ``Var v = (sigma_t^2 + sigma_{t-1}^2) / dt^2 + V_FLOOR`` (``sigma_0 = 0``; the floor of
  (0.25 m/s)^2 keeps the first step's range from being degenerate).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from data.prediction import Prediction

from .game import Agent
from .config import PlannerConfig

V_FLOOR = 0.25 ** 2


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
