"""Online calibration of the predictor's ellipses: per-step quantile tracking.

The offline calibration (:mod:`models.calibration`) fixes the covariance on the training
roundabout's dev files; on a layout it never saw the ellipses can be too small, and no
rule fitted offline can know by how much. A deployed predictor sees its own errors as
they resolve, and the tracker here uses exactly that.

**Score.** For a prediction made at frame ``t`` and its minADE mode ``k`` (the mode the
coverage metric scores), the squared Mahalanobis distance of the truth at horizon step
``f`` under the offline-calibrated covariance: ``s[f] = m2(y[t+f] - mu_k[f]; Sigma_k[f])``.
Under a calibrated Gaussian ``s ~ chi2(2)`` and the level-``L`` ellipse is
``s <= -2 ln(1 - L)``.

**Update** (quantile tracking: Angelopoulos, Candes & Tibshirani, *Conformal PID
Control*, NeurIPS 2023, the P term; Gibbs & Candes, *Adaptive Conformal Inference*,
NeurIPS 2021, applied to the threshold), per level ``L`` (miss rate ``alpha = 1 - L``)
and step ``f``, on the log score (a monotone transform of a score is a valid score, and
in the log a step is a relative change of the ellipse's area)::

    err_t     = 1[log s_t[f] > q_t[L, f]]
    q_{t+1}   = clip(q_t + eta (err_t - alpha), q_0 - log(cap), q_0 + log(cap))

started at ``q_0 = log(-2 ln(1 - L))``, the offline calibration's own threshold. Each
update moves the area by at most a factor ``exp(eta (1 - alpha))``; the clip bounds the
threshold to within ``cap`` times the offline one either way, so it never goes infinite.
While no clip binds, for *any* sequence of scores the long-run miss rate obeys
``|mean(err) - alpha| <= (max q - min q) / (eta T)`` (the telescoping sum of the
updates): coverage is guaranteed without assuming the data exchangeable.

**Timing.** The score needs the minADE mode, which needs the whole future: a prediction
is scored once its last step has resolved (frame ``t + F``), never before its truth
exists. The covariance the planner receives is scaled by the 90% level's factor
``exp(q[0.9, f]) / (-2 ln 0.1)`` per step (:meth:`QuantileTracker.factors`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEVELS = (0.5, 0.9, 0.95)
PLANNER_LEVEL = 0.9


def chi2_2(level: float | np.ndarray) -> np.ndarray:
    """The ``level`` quantile of chi-square with 2 degrees of freedom: ``-2 ln(1 - L)``."""
    return -2.0 * np.log(1.0 - np.asarray(level, float))


@dataclass(frozen=True)
class TrackerConfig:
    """The tracker's step and bounds.

    ``rate``: ``eta``, the step of the log threshold per resolved prediction. 0.01 makes
    the stationary ripple of the 90% threshold about 4% of the area (variance ``~ eta
    alpha (1 - alpha) / (2 p)``, ``p`` the log score's density at the quantile, 0.23 for
    chi2(2)) and lets a mis-sized threshold decay towards the right one with a time
    constant of ``1 / (eta p)``, about 430 resolved predictions, a few minutes of a
    roundabout's traffic; chosen from these two figures, not fitted on any evaluation
    file.
    ``cap``: the threshold stays within this factor of the offline one either way.
    ``levels``: the tracked levels; the planner's covariance follows ``PLANNER_LEVEL``.
    """

    rate: float = 0.01
    cap: float = 100.0
    levels: tuple[float, ...] = LEVELS

    def __post_init__(self) -> None:
        if not (np.isfinite(self.rate) and 0 < self.rate <= 1):
            raise ValueError("TrackerConfig.rate: in (0, 1]")
        if not (np.isfinite(self.cap) and self.cap > 1):
            raise ValueError("TrackerConfig.cap: finite and > 1")
        lv = tuple(float(v) for v in self.levels)
        if not lv or any(not 0 < v < 1 for v in lv) or PLANNER_LEVEL not in lv:
            raise ValueError(f"TrackerConfig.levels: in (0, 1), including {PLANNER_LEVEL}")
        object.__setattr__(self, "levels", lv)


class QuantileTracker:
    """Log thresholds ``q [L, F]`` per level and horizon step (mutable state; one per
    stream). ``steps``: the horizon ``F``."""

    def __init__(self, steps: int, cfg: TrackerConfig = TrackerConfig()) -> None:
        if steps < 1:
            raise ValueError("QuantileTracker: steps >= 1")
        self.cfg = cfg
        self.alpha = 1.0 - np.asarray(cfg.levels)[:, None]  # [L, 1]
        self.q0 = np.log(chi2_2(np.asarray(cfg.levels)))[:, None] * np.ones((1, steps))
        self.q = self.q0.copy()
        self.lo, self.hi = self.q0 - np.log(cfg.cap), self.q0 + np.log(cfg.cap)
        self.updates = 0
        self.clipped = 0

    def thresholds(self) -> np.ndarray:
        """``[L, F]`` thresholds on the squared Mahalanobis score (``exp q``)."""
        return np.exp(self.q)

    def factors(self) -> np.ndarray:
        """``[F]`` covariance factors: the planner level's threshold over its nominal
        one (1 at the start: the offline calibration)."""
        i = self.cfg.levels.index(PLANNER_LEVEL)
        return np.exp(self.q[i] - self.q0[i])

    def update(self, scores: np.ndarray) -> None:
        """One resolved prediction's squared Mahalanobis scores ``[F]`` (> 0)."""
        log_s = np.log(np.maximum(np.asarray(scores, float), 1e-300))[None, :]
        step = self.q + self.cfg.rate * ((log_s > self.q) - self.alpha)
        self.clipped += int(np.any((step < self.lo) | (step > self.hi)))
        self.q = np.clip(step, self.lo, self.hi)
        self.updates += 1

    def state(self) -> dict:
        return {"updates": self.updates, "clipped": self.clipped,
                "factors": [float(v) for v in self.factors()]}
