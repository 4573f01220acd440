"""The prediction contract between predictors and the planner (numpy only).

A :class:`Prediction` is one agent's multimodal future in world coordinates:
``modes [K, T, 2]`` (metres), ``probs [K]`` (sum 1), ``covs [K, T, 2, 2]`` (symmetric
positive definite, m^2). Step ``i`` (0-based) of every mode is the position at time
``t0 + (i + 1) * dt``: ``t0`` is the timestamp (s) of the current state, which is not
part of the prediction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import DataError

PROB_TOLERANCE = 1e-4


def mixture_arrays(obj) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A Gaussian mixture's ``modes``, ``probs`` and ``covs`` (attributes of ``obj``) as
    float64 arrays, for its validation."""
    return tuple(np.asarray(getattr(obj, n), dtype=np.float64) for n in ("modes", "probs", "covs"))


def store_mixture(obj, modes: np.ndarray, probs: np.ndarray, covs: np.ndarray) -> None:
    """Sets a frozen mixture's validated arrays, its probabilities renormalised."""
    object.__setattr__(obj, "modes", modes)
    object.__setattr__(obj, "probs", probs / probs.sum())
    object.__setattr__(obj, "covs", covs)


@dataclass(frozen=True)
class Prediction:
    modes: np.ndarray
    probs: np.ndarray
    covs: np.ndarray
    dt: float
    t0: float
    agent_id: int

    def __post_init__(self) -> None:
        modes, probs, covs = mixture_arrays(self)
        if modes.ndim != 3 or modes.shape[2] != 2 or modes.shape[0] < 1 or modes.shape[1] < 1:
            raise DataError(f"Prediction.modes must be [K, T, 2], got {modes.shape}")
        k, t = modes.shape[:2]
        if probs.shape != (k,):
            raise DataError(f"Prediction.probs must be [{k}], got {probs.shape}")
        if covs.shape != (k, t, 2, 2):
            raise DataError(f"Prediction.covs must be [{k}, {t}, 2, 2], got {covs.shape}")
        for name, a in (("modes", modes), ("probs", probs), ("covs", covs)):
            if not np.all(np.isfinite(a)):
                raise DataError(f"Prediction.{name} must be finite")
        if np.any(probs < 0) or abs(probs.sum() - 1.0) > PROB_TOLERANCE:
            raise DataError(f"Prediction.probs must be >= 0 and sum to 1, got sum {probs.sum()}")
        if not np.allclose(covs, np.swapaxes(covs, -1, -2), atol=1e-9):
            raise DataError("Prediction.covs must be symmetric")
        det = covs[..., 0, 0] * covs[..., 1, 1] - covs[..., 0, 1] ** 2
        if np.any(covs[..., 0, 0] <= 0) or np.any(det <= 0):
            raise DataError("Prediction.covs must be positive definite")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise DataError(f"Prediction.dt must be positive, got {self.dt}")
        store_mixture(self, modes, probs, covs)

    @property
    def k(self) -> int:
        return self.modes.shape[0]

    @property
    def steps(self) -> int:
        return self.modes.shape[1]

    @property
    def horizon_s(self) -> float:
        return self.steps * self.dt

    @property
    def times(self) -> np.ndarray:
        """Absolute time of each step ``[T]``."""
        return self.t0 + self.dt * np.arange(1, self.steps + 1)

    def most_likely(self) -> np.ndarray:
        """The most probable mode ``[T, 2]``."""
        return self.modes[int(np.argmax(self.probs))]

    def resample(self, dt: float = 0.5, steps: int = 5) -> "Prediction":
        """Linear interpolation (positions and covariances) onto ``t0 + dt * (1..steps)``.

        The grid must lie inside the prediction's span ``[t0 + self.dt, t0 + horizon]``
        (the present position is not part of a prediction), else :class:`DataError`.
        """
        if not (dt > 0 and steps >= 1):
            raise DataError(f"resample needs dt > 0 and steps >= 1, got {dt}, {steps}")
        src = np.arange(1, self.steps + 1) * self.dt
        dst = np.arange(1, steps + 1) * dt
        if dst[-1] > src[-1] + 1e-9 or dst[0] < src[0] - 1e-9:
            raise DataError(f"cannot resample {steps} x {dt} s from a {self.steps} x "
                            f"{self.dt:g} s prediction")
        if self.steps == 1:
            return Prediction(np.repeat(self.modes, steps, 1), self.probs,
                              np.repeat(self.covs, steps, 1), dt, self.t0, self.agent_id)
        idx = np.clip(np.searchsorted(src, dst - 1e-9), 1, self.steps - 1)
        w = ((dst - src[idx - 1]) / (src[idx] - src[idx - 1]))[None, :, None]
        modes = (1 - w) * self.modes[:, idx - 1] + w * self.modes[:, idx]
        covs = ((1 - w)[..., None] * self.covs[:, idx - 1] + w[..., None] * self.covs[:, idx])
        return Prediction(modes, self.probs, covs, dt, self.t0, self.agent_id)

    @classmethod
    def from_ground_truth(cls, future: np.ndarray, dt: float, t0: float, agent_id: int,
                          rng: np.random.Generator, k: int = 6,
                          sigma_m: float = 0.4) -> "Prediction":
        """The paper's noisy ground truth: ``k`` copies of ``future [T, 2]``, each point
        perturbed by N(0, sigma_m^2) per axis, equal probabilities, covariance sigma_m^2 I."""
        future = np.asarray(future, dtype=np.float64)
        if future.ndim != 2 or future.shape[1] != 2:
            raise DataError(f"ground truth must be [T, 2], got {future.shape}")
        if not (k >= 1 and sigma_m > 0):
            raise DataError(f"noisy ground truth needs k >= 1 and sigma > 0, got {k}, {sigma_m}")
        modes = future[None] + rng.normal(0.0, sigma_m, (k, *future.shape))
        covs = np.broadcast_to(np.eye(2) * sigma_m ** 2, (k, len(future), 2, 2)).copy()
        return cls(modes, np.full(k, 1.0 / k), covs, dt, t0, agent_id)
