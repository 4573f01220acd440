"""Covariance calibration of the combined ensemble, fitted on the dev files.

The combined covariance of a mode (:func:`models.ensemble.combine`) is the members' own,
*aleatoric* part ``A`` plus their spread, the *epistemic* part ``E``. The calibration
rescales the aleatoric part only, with one factor per (current-speed band, horizon step):

    Sigma_cal[b, f] = s[band(v), f] * A[b, f] + E[b, f]

``s[c, f]`` is chosen so that, on the dev windows of band ``c``, exactly ``level`` of the
ground-truth points at step ``f`` lie inside the minADE mode's ``level`` ellipse
(coverage is monotone in ``s``; bisection on ``log s``).

Why so: the dev files come from the training roundabout, where the members agree, so
dev data can tell how wrong the members' own variances are but not how their
disagreement grows on a layout never seen; that term is left as the members give it, so
that on a new roundabout the covariances widen by as much as the members disagree
there. Why per step and band: the winner-takes-all training leaves the variance's error
depending on the horizon and on how fast the car is going (standing, creeping to a
yield line, turning, cruising), and one scalar cannot fit them all at once. Bands with
fewer than :data:`MIN_WINDOWS` dev windows take the pooled per-step factor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data.metrics import mahalanobis2

CALIBRATIONS = ("banded", "scalar", "none")  # as fitted; the previous single scale; none
SPEED_EDGES = (1.0, 4.0, 8.0)  # m/s: standing, creeping/yielding, turning, cruising
MIN_WINDOWS = 200
S_RANGE = (1e-3, 1e3)


@dataclass(frozen=True)
class CovCalibration:
    """Aleatoric scale factors ``scales [len(edges) + 1, F]`` by speed band and step."""

    edges: tuple[float, ...]
    scales: np.ndarray
    level: float

    def __post_init__(self) -> None:
        s = np.asarray(self.scales)
        if s.ndim != 2 or s.shape[0] != len(self.edges) + 1 or not np.all(s > 0):
            raise ValueError("CovCalibration: scales [bands, F] > 0, bands = len(edges) + 1")
        if list(self.edges) != sorted(self.edges) or not 0 < self.level < 1:
            raise ValueError("CovCalibration: increasing edges, 0 < level < 1")

    def factors(self, speed: np.ndarray) -> np.ndarray:
        """``[B, F]`` factors for current speeds ``speed [B]`` (m/s)."""
        return np.asarray(self.scales)[np.searchsorted(self.edges, speed, side="right")]

    def apply(self, aleatoric: np.ndarray, epistemic: np.ndarray,
              speed: np.ndarray) -> np.ndarray:
        """``Sigma_cal [B, K, F, 2, 2]`` from the two parts (same shape) and ``speed [B]``."""
        f = self.factors(speed)[:, None, :, None, None]
        return f * aleatoric + epistemic

    def to_meta(self) -> dict:
        return {"edges": list(self.edges), "scales": np.asarray(self.scales).tolist(),
                "level": self.level}

    @classmethod
    def from_meta(cls, doc: dict) -> "CovCalibration":
        return cls(tuple(float(e) for e in doc["edges"]), np.asarray(doc["scales"], float),
                   float(doc["level"]))


def fit_scales(diff: np.ndarray, aleatoric: np.ndarray, epistemic: np.ndarray,
               level: float, iterations: int = 40) -> np.ndarray:
    """Per-step factors ``[F]`` with exactly ``level`` coverage: ``diff [B, F, 2]`` (truth
    minus the minADE mode), ``aleatoric``/``epistemic [B, F, 2, 2]`` of that mode."""
    q = -2.0 * np.log(1.0 - level)
    lo = np.full(diff.shape[1], np.log(S_RANGE[0]))
    hi = np.full(diff.shape[1], np.log(S_RANGE[1]))
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        sigma = np.exp(mid)[None, :, None, None] * aleatoric + epistemic
        cov = np.mean(mahalanobis2(diff, sigma)[0] <= q, axis=0)
        lo, hi = np.where(cov < level, mid, lo), np.where(cov < level, hi, mid)
    return np.exp(0.5 * (lo + hi))


def fit(diff: np.ndarray, aleatoric: np.ndarray, epistemic: np.ndarray, speed: np.ndarray,
        level: float = 0.9, edges: tuple[float, ...] = SPEED_EDGES) -> CovCalibration:
    """The calibration of the minADE modes' ``diff [B, F, 2]``, parts ``[B, F, 2, 2]`` and
    current speeds ``speed [B]`` (dev windows)."""
    pooled = fit_scales(diff, aleatoric, epistemic, level)
    band = np.searchsorted(edges, speed, side="right")
    rows = []
    for c in range(len(edges) + 1):
        sel = band == c
        rows.append(fit_scales(diff[sel], aleatoric[sel], epistemic[sel], level)
                    if sel.sum() >= MIN_WINDOWS else pooled)
    return CovCalibration(tuple(edges), np.stack(rows), level)


def current_speed(samples: dict) -> np.ndarray:
    """``[B]`` speeds (m/s) of the samples' last history state."""
    return np.linalg.norm(samples["hist"][:, -1, 2:4].astype(np.float64), axis=-1)
