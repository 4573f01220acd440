"""Trajectory-prediction metrics (numpy; shapes in each docstring).

* ``minADE_K`` / ``minFDE_K``: the minimum over the K modes of the average / final
  displacement, each minimised on its own (the usual INTERACTION convention).
* ``MR_K`` (INTERPRET definition): a mode misses when its final point, in the ground
  truth's final heading frame, is more than 1 m off laterally, or off longitudinally by
  more than 1 m (final speed v < 1.4 m/s), 1 + (v - 1.4) / (11 - 1.4) m (1.4 <= v <= 11),
  or 2 m (v > 11); a window misses when every mode misses.
* ``NLL``: the negative log-likelihood of the whole ground-truth trajectory under the
  predicted Gaussian mixture (each mode's steps independent), divided by the number of
  steps (nats per step).
* ``coverage`` at level L: the share of ground-truth points (all steps) inside the
  chi-square(2) level-L ellipse of the minADE mode, i.e. with squared Mahalanobis distance
  <= -2 ln(1 - L).
"""

from __future__ import annotations

import numpy as np

LOG_2PI = np.log(2 * np.pi)


def displacements(modes: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean errors ``[B, K, T]`` of ``modes [B, K, T, 2]`` against ``gt [B, T, 2]``."""
    return np.linalg.norm(modes - gt[:, None], axis=-1)


def min_ade_fde(modes: np.ndarray, gt: np.ndarray):
    """``(minADE [B], minFDE [B], index of the minADE mode [B])``."""
    d = displacements(modes, gt)
    ade = d.mean(-1)
    return ade.min(1), d[..., -1].min(1), ade.argmin(1)


def miss_threshold(speed: np.ndarray) -> np.ndarray:
    """Longitudinal miss threshold (m) for final speeds ``[B]`` (m/s)."""
    v = np.asarray(speed, dtype=np.float64)
    return np.where(v < 1.4, 1.0, np.where(v > 11.0, 2.0, 1.0 + (v - 1.4) / (11.0 - 1.4)))


def misses(final: np.ndarray, gt_final: np.ndarray, gt_heading: np.ndarray,
           gt_speed: np.ndarray) -> np.ndarray:
    """Whether every mode misses: ``final [B, K, 2]``, ``gt_final [B, 2]``, heading and
    speed of the ground truth's final state ``[B]``. Returns bool ``[B]``."""
    err = final - gt_final[:, None]
    c, s = np.cos(gt_heading)[:, None], np.sin(gt_heading)[:, None]
    lon = np.abs(err[..., 0] * c + err[..., 1] * s)
    lat = np.abs(-err[..., 0] * s + err[..., 1] * c)
    miss = (lat > 1.0) | (lon > miss_threshold(gt_speed)[:, None])
    return miss.all(axis=1)


def mahalanobis2(diff: np.ndarray, covs: np.ndarray):
    """Squared Mahalanobis distances ``[...]`` of ``diff [..., 2]`` under ``covs
    [..., 2, 2]``, and the determinants."""
    a, b, d = covs[..., 0, 0], covs[..., 0, 1], covs[..., 1, 1]
    det = a * d - b * b
    x, y = diff[..., 0], diff[..., 1]
    return (d * x * x - 2 * b * x * y + a * y * y) / det, det


def coverage(modes: np.ndarray, covs: np.ndarray, gt: np.ndarray, best: np.ndarray,
             levels=(0.5, 0.9, 0.95)) -> dict[str, float]:
    """Share of ground-truth points inside the level-L ellipse of mode ``best [B]``.

    ``modes [B, K, T, 2]``, ``covs [B, K, T, 2, 2]``, ``gt [B, T, 2]``.
    """
    inside = inside_ellipses(modes, covs, gt, best)
    return {f"{lv:g}": float(np.mean(inside(lv))) for lv in levels}


def coverage_by_step(modes: np.ndarray, covs: np.ndarray, gt: np.ndarray, best: np.ndarray,
                     levels=(0.5, 0.9, 0.95)) -> dict[str, list[float]]:
    """:func:`coverage` per horizon step: ``{"L": [T values]}``."""
    inside = inside_ellipses(modes, covs, gt, best)
    return {f"{lv:g}": [float(v) for v in np.mean(inside(lv), 0)] for lv in levels}


def inside_ellipses(modes, covs, gt, best):
    """``level -> [B, T]`` bool: the ground-truth points inside mode ``best``'s level
    ellipse (the chi-square(2) quantile ``-2 ln(1 - level)``)."""
    rows = np.arange(len(gt))
    m2, _ = mahalanobis2(gt - modes[rows, best], covs[rows, best])
    return lambda lv: m2 <= -2.0 * np.log(1.0 - lv)


def mixture_nll(modes: np.ndarray, probs: np.ndarray, covs: np.ndarray,
                gt: np.ndarray) -> np.ndarray:
    """Per-step NLL ``[B]`` of ``gt [B, T, 2]`` under the mixture (``probs [B, K]``)."""
    m2, det = mahalanobis2(gt[:, None] - modes, covs)
    log_n = -0.5 * (m2 + np.log(det)) - LOG_2PI  # [B, K, T]
    log_mode = np.log(np.maximum(probs, 1e-300)) + log_n.sum(-1)
    top = log_mode.max(1, keepdims=True)
    log_lik = top[:, 0] + np.log(np.exp(log_mode - top).sum(1))
    return -log_lik / gt.shape[1]


def constant_velocity(position: np.ndarray, velocity: np.ndarray, steps: int,
                      dt: float) -> np.ndarray:
    """``[B, steps, 2]`` straight-line extrapolation of ``position``/``velocity [B, 2]``."""
    t = dt * np.arange(1, steps + 1)
    return position[:, None] + velocity[:, None] * t[None, :, None]
