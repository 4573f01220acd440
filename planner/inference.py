"""Online Bayesian inference of the opponent's courtesy gamma (paper Algorithm 3).

M candidates ``gamma^i`` carry weights ``w^i`` (the prior). Each observation updates
``w^i <- w^i p(obs | gamma^i)``, normalised; the estimate is the posterior mean.

**Observation.** The opponent's acceleration over the last ``window`` simulation steps,
``a_obs = (v_k - v_{k-r}) / (r dt)`` (speeds differentiated, so noisy), taken at the
decision state ``x_{k-r}``. It is matched to the action set softly,
``m_j ∝ exp(-(a_obs - a_j)^2 / (2 sigma_a^2))``, so an observation between or outside
the actions (say -4 m/s^2) weighs the nearest actions instead of breaking the update.

**Likelihood** (maximum entropy, Eq. update probability): ``p(obs | gamma) = sum_j m_j
pi_j(gamma)`` with ``pi_j(gamma) = softmax_j(R_j(gamma) / T)``.

**How R(U, gamma) is evaluated.** Courtesy must be identifiable: an opponent action's
reward has to include what it does to *both* agents over the horizon, otherwise the
courtesy term is the same for every opponent action and cancels in the softmax. So
``R_j(gamma)`` is the value of the opponent taking action ``a_j`` at the decision state
and then its best continuation: ``max_c [gamma E_O(j, c) + (1 - gamma) E_E(j, c)]`` over
the continuations ``c`` that hold one acceleration of the action set for the rest of the
horizon, with the ego responding by whichever of the plan it had made at the decision
state or a held acceleration serves its own reward best. ``E_O``,
``E_E`` are the two agents' egoism rewards over the horizon (normalised like the
search's), and a collision at any sub-step scores 0 for both. Observations at which
the opponent's choice leaves the ego's egoism unchanged are skipped (:func:`informative`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from data.errors import DataError

from .config import PlannerConfig
from .game import GameArrays
from .kernel import RSCALE, play
from .search import params


@dataclass(frozen=True)
class InferenceConfig:
    candidates: tuple[float, ...] = tuple(np.round(np.linspace(0.0, 1.0, 11), 2))
    prior: tuple[float, ...] | None = None  # uniform
    window: int = 5
    temperature: float = 0.01
    accel_sigma: float = 0.5

    def __post_init__(self) -> None:
        c = np.asarray(self.candidates, dtype=float)
        if len(c) < 2 or np.any((c < 0) | (c > 1)):
            raise DataError("gamma candidates: at least two values in [0, 1]")
        if self.prior is not None and (len(self.prior) != len(c) or min(self.prior) < 0
                                       or sum(self.prior) <= 0):
            raise DataError("the prior needs one non-negative weight per candidate")
        if not (self.window >= 1 and self.temperature > 0 and self.accel_sigma > 0):
            raise DataError("window >= 1, temperature > 0 and accel_sigma > 0 are required")


def informative(values: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether the opponent's choice changes the ego's egoism at all. If it does not (no
    interaction within the horizon), the courtesy term is the same for every opponent
    action and an observation says nothing about gamma; worse, it would still pull the
    estimate towards 1, because ``gamma`` then only scales the opponent's own egoism,
    i.e. acts as a rationality. Such observations are skipped."""
    e = values[..., 0]
    return bool(e.max() - e.min() > tol)


@njit(cache=True)
def _action_values(pe, po, dims, vmax, state, actions, ego_plan, gamma_e, P):
    n, a = ego_plan.shape[0], actions.shape[0]
    out = np.zeros((a, a, 2))
    opp = np.zeros(n)
    ego = np.zeros(n)
    states = np.zeros((n + 1, 4))
    for j in range(a):
        for c in range(a):
            opp[0] = actions[j]
            opp[1:] = actions[c]
            best, be, bo = -1.0, 0.0, 0.0
            for e in range(a + 1):  # the ego's response: its plan or a held acceleration
                if e == a:
                    ego[:] = ego_plan
                else:
                    ego[:] = actions[e]
                safe, fe, fo = play(pe, po, dims, vmax, state, ego, opp, P, states)
                if safe:
                    fe, fo = fe / P[RSCALE], fo / P[RSCALE]
                else:
                    fe, fo = 0.0, 0.0
                r = gamma_e * fe + (1.0 - gamma_e) * fo
                if r > best:
                    best, be, bo = r, fe, fo
            out[j, c, 0], out[j, c, 1] = be, bo
    return out


def action_values(g: GameArrays, cfg: PlannerConfig, state: np.ndarray,
                  ego_plan: np.ndarray) -> np.ndarray:
    """``E [A, A, 2]``: the (ego, opponent) egoism over the horizon, normalised to [0, 1],
    when the opponent takes action j and then holds action c, and the ego responds with
    whichever of its plan ``ego_plan [N]`` or a held acceleration serves its own reward
    best (so the opponent's choice changes what the ego can do). A collision scores 0."""
    return _action_values(g.path_e, g.path_o, g.dims, g.vmax,
                          np.asarray(state, dtype=np.float64),
                          np.asarray(cfg.actions, dtype=np.float64),
                          np.asarray(ego_plan, dtype=np.float64), float(g.gamma[0]),
                          params(cfg, "sv"))


class GammaEstimator:
    """Posterior over the candidate gammas (log weights, so long runs never underflow)."""

    def __init__(self, cfg: InferenceConfig | None = None) -> None:
        self.cfg = cfg or InferenceConfig()
        self.gammas = np.asarray(self.cfg.candidates, dtype=float)
        prior = (np.ones(len(self.gammas)) if self.cfg.prior is None
                 else np.asarray(self.cfg.prior, dtype=float))
        self.log_w = np.log(np.maximum(prior / prior.sum(), 1e-300))

    @property
    def weights(self) -> np.ndarray:
        w = np.exp(self.log_w - self.log_w.max())
        return w / w.sum()

    @property
    def estimate(self) -> float:
        return float(self.weights @ self.gammas)

    def likelihood(self, values: np.ndarray, actions, a_obs: float) -> np.ndarray:
        """``p(obs | gamma^i) [M]`` from :func:`action_values` output ``[A, A, 2]``."""
        g = self.gammas[:, None, None]
        r = (g * values[None, :, :, 1] + (1 - g) * values[None, :, :, 0]).max(-1)  # [M, A]
        z = r / self.cfg.temperature
        pi = np.exp(z - z.max(1, keepdims=True))
        pi /= pi.sum(1, keepdims=True)
        acts = np.asarray(actions, dtype=float)
        m = np.exp(-0.5 * ((a_obs - acts) / self.cfg.accel_sigma) ** 2)
        if m.sum() <= 0:  # far outside the action set: the nearest action
            m = (np.abs(a_obs - acts) == np.abs(a_obs - acts).min()).astype(float)
        return pi @ (m / m.sum())

    def update(self, likelihood: np.ndarray) -> float:
        """Multiplies in one observation's likelihood ``[M]``; returns the new estimate."""
        lik = np.asarray(likelihood, dtype=float)
        if lik.ndim == 0:
            raise DataError("the likelihood needs one value per candidate")
        if lik.shape != self.gammas.shape or np.any(~np.isfinite(lik)) or np.any(lik < 0):
            raise DataError("the likelihood needs one finite, non-negative value per candidate")
        if lik.max() > 0:
            self.log_w = self.log_w + np.log(np.maximum(lik, 1e-300))
            self.log_w -= self.log_w.max()
        return self.estimate
