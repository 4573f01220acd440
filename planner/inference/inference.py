"""Online Bayesian inference of the opponent's courtesy gamma (paper Algorithm 3).

M candidates ``gamma^i`` carry weights ``w^i`` (the prior); the estimate is the
posterior mean. Each observation ``o_k`` (the opponent's acceleration over the last
``window`` simulation steps) updates the log weights by a *weighted* log likelihood:

.. math::

    \\log w^i_k = \\log w^i_{k-1} + \\kappa\\,\\lambda_k \\log p(o_k \\mid \\gamma^i),\\qquad
    p(o \\mid \\gamma^i) = \\sum_j m_j(o)\\, \\pi_{ij},\\qquad
    \\kappa = \\min\\!\\left(1, \\frac{r}{L}\\right),

``m_j(o) ∝ exp(-(o - a_j)^2 / (2 sigma_a^2))`` matching the observation against the
acceleration each action ``j`` *would have shown* over the window (a speed cannot leave
``[0, v_max]``, so at the bounds several actions show the same; ``sigma_a = 0.25
m/s^2``), ``L`` the observations per independent decision (:data:`RUN_LENGTHS`). The law
``pi_ij`` of the opponent's first action under candidate ``i`` comes from one of two
sources (``InferenceConfig.law``):

* ``"learned"``: a :class:`~planner.inference.LawDecision` ``(pi [M, A], lambda = 1)`` from an
  :class:`~planner.inference.OpponentLaw` the composition root hands to the loop, the
  opponent's law over its search seeds (learned offline, ``docs/law.md``); ``L = 1``.
* ``"search"``: values ``R [M, A]`` from searches of the opponent's own game
  (:mod:`planner.inference.sources`; one at the estimate, or one per
  candidate), turned into a law of ranks:

.. math::

    \\pi_{ij} = (1 - \\epsilon) \\frac{\\sum_{i'} K_h(\\gamma^i - \\gamma^{i'})\\,
    \\hat\\pi_{i'j}}{\\sum_{i'} K_h(\\gamma^i - \\gamma^{i'})} + \\frac{\\epsilon}{A_i},\\qquad
    \\hat\\pi_{ij} \\propto \\exp\\!\\big(-\\bar\\rho_j(\\gamma^i) / T\\big),

    \\bar\\rho_j(\\gamma) = \\sum_{k \\ne j} \\Phi\\!\\left(\\frac{R_k(\\gamma) - R_j(\\gamma)}
    {\\sqrt{\\sigma_k(\\gamma)^2 + \\sigma_j(\\gamma)^2}}\\right),\\qquad
    \\lambda = \\max\\!\\left(0,\\ 1 - \\frac{\\overline{\\sigma_E^2}}{D_E^2}\\right),

  ``R_j(gamma) = gamma E_O,j + (1 - gamma) E_E,j`` the opponent's mean searched reward
  of its first action ``j`` (``E_O``, ``E_E`` the two agents' mean normalised egoism
  through ``j``; linear in gamma, so one search gives every candidate's values),
  ``sigma`` the larger of a mean's standard error and its split-half error
  (:class:`planner.search.ActionStats`), ``rho`` the expected rank of ``j`` under
  that noise, ``D_E^2`` the sample variance of ``E_E`` across the available actions and
  ``mean sigma_E^2`` its mean squared error (``lambda``: the share of the spread that is
  signal), ``K_h(d) = exp(-d^2 / (2 h^2))`` over the candidates that have values,
  ``A_i`` the actions available to candidate ``i``; ``(T, h, epsilon)`` per mode in
  :data:`LAWS` (:class:`RankLaw`), ``L = 1.5``. With one search per candidate, ``lambda`` is the
  posterior-weighted mean of the candidates'.

**Pruning.** With ``searches="candidates"`` a candidate whose weight falls below
``prune`` times the largest is not searched any more (its likelihood is then the
smallest of the searched candidates' without pooling, so it never gains; with pooling,
its neighbours' law). How each constant was measured: ``docs/search_law.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr


from .law import LawDecision

SEARCHES = ("estimate", "candidates")
# where each candidate's law of the opponent's first action comes from: a learned law
# (:mod:`planner.inference.law`, handed in by the composition root) or the searches above
LAW_SOURCES = ("learned", "search")
# observations per independent decision by law source (*Correlated observations*): a
# search's law errs alike at nearly the same state, the learned law is the law over the
# opponent's seeds, and those are independent from step to step
RUN_LENGTHS = {"search": 1.5, "learned": 1.0}
PRUNE = 1e-4  # with one search per candidate: not searched below PRUNE x the largest weight


@dataclass(frozen=True)
class RankLaw:
    """The search law's law of ranks (:func:`rank_law`): the temperature ``T`` (> 0), the
    pool width ``h`` over the candidates (>= 0; 0: each its own) and the lapse
    ``epsilon`` (the share of actions taken at random, in [0, 1))."""

    temperature: float
    pool_width: float = 0.0
    lapse: float = 0.0

    def __post_init__(self) -> None:
        if not (self.temperature > 0 and self.pool_width >= 0 and 0 <= self.lapse < 1):
            raise ValueError("the rank law needs temperature > 0, pool_width >= 0 and "
                             "0 <= lapse < 1")


# each search mode's law; see *Pooling and lapses* in docs/search_law.md
LAWS = {"estimate": RankLaw(0.3), "candidates": RankLaw(0.08, 0.13, 0.045)}


@dataclass(frozen=True)
class InferenceConfig:
    """The ego's belief about the opponent's gamma: the ``candidates`` (at least two in
    [0, 1]) and their ``prior`` (None: uniform); an observation is the opponent's mean
    acceleration over ``window`` simulation steps, matched with ``accel_sigma`` (m/s^2);
    ``law`` (:data:`LAW_SOURCES`) names where each candidate's law of the opponent's
    first action comes from, and for the search law ``searches`` (:data:`SEARCHES`) how
    many searches make it and ``rank`` its law of ranks (None: the mode's,
    :data:`LAWS`); with one search per candidate, ``prune`` (*Pruning*). The
    observations per independent decision ``run_length`` follow from ``law``
    (:data:`RUN_LENGTHS`)."""

    candidates: tuple[float, ...] = tuple(np.round(np.linspace(0.0, 1.0, 11), 2))
    prior: tuple[float, ...] | None = None
    window: int = 1
    accel_sigma: float = 0.25
    law: str = "search"
    searches: str = "estimate"
    rank: RankLaw | None = None
    prune: float = PRUNE

    def __post_init__(self) -> None:
        if self.law not in LAW_SOURCES:
            raise ValueError(f"law must be one of {', '.join(LAW_SOURCES)}")
        if self.searches not in SEARCHES:
            raise ValueError(f"searches must be one of {', '.join(SEARCHES)}")
        if self.rank is None:
            object.__setattr__(self, "rank", LAWS[self.searches])
        if not isinstance(self.rank, RankLaw):
            raise TypeError("rank must be a RankLaw")
        c = np.asarray(self.candidates, dtype=float)
        if len(c) < 2 or np.any((c < 0) | (c > 1)):
            raise ValueError("gamma candidates: at least two values in [0, 1]")
        if self.prior is not None and (len(self.prior) != len(c) or min(self.prior) < 0
                                       or sum(self.prior) <= 0):
            raise ValueError("the prior needs one non-negative weight per candidate")
        if not (self.window >= 1 and self.accel_sigma > 0 and 0 <= self.prune < 1):
            raise ValueError("window >= 1, accel_sigma > 0 and 0 <= prune < 1 are required")

    @property
    def run_length(self) -> float:
        """Observations per independent decision (``kappa = min(1, window / L)``)."""
        return RUN_LENGTHS[self.law]

    def weight(self, lam: float) -> float:
        """An observation's weight ``kappa lambda``, ``kappa = min(1, window /
        run_length)``."""
        return min(1.0, self.window / self.run_length) * lam


def expected_ranks(values: np.ndarray, se: np.ndarray) -> np.ndarray:
    """``rho [M, A]``: each action's expected rank (0 = best) when the values ``R [M, A]``
    carry independent Gaussian errors of standard deviation ``se [M, A]``; NaN values
    (unavailable actions) neither rank nor are beaten. Exact ties (or both errors 0 and
    equal values) count one half."""
    r = np.asarray(values, dtype=float)
    s = np.nan_to_num(np.asarray(se, dtype=float), nan=0.0)
    ok = np.isfinite(r)
    diff = r[:, None, :] - r[:, :, None]  # [M, j, k] = R_k - R_j
    scale = np.sqrt(s[:, None, :] ** 2 + s[:, :, None] ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(scale > 0, diff / np.where(scale > 0, scale, 1.0),
                     np.sign(diff) * np.inf)
    p = np.where(diff == 0, 0.5, ndtr(z))
    both = ok[:, None, :] & ok[:, :, None]
    eye = np.eye(r.shape[1], dtype=bool)[None]
    p = np.where(both & ~eye, p, 0.0)
    return np.where(ok, p.sum(2), np.nan)


def shown_accelerations(v_then: float, span: float, vmax: float, actions) -> list[float]:
    """``[A]``: the acceleration each of ``actions`` would show over ``span`` seconds from
    the speed ``v_then`` (:func:`planner.game.advance` keeps the speed in ``[0,
    vmax]``, so at the bounds several actions show the same)."""
    from ..game.dynamics import advance
    return [(advance(0.0, v_then, a, span, vmax)[1] - v_then) / span for a in actions]


def evidence(ego: np.ndarray, ego_se: np.ndarray) -> float:
    """``lambda`` in [0, 1) from the ego's mean egoism per opponent action ``[A]`` and its
    standard errors ``[A]`` (NaN: unavailable): the share of the spread across actions
    that is not search noise; 0 with fewer than two available actions."""
    ok = np.isfinite(ego) & np.isfinite(ego_se)
    if ok.sum() < 2:
        return 0.0
    spread = float(np.var(ego[ok], ddof=1))
    if spread <= 0:
        return 0.0
    return max(0.0, 1.0 - float(np.mean(ego_se[ok] ** 2)) / spread)


def rank_law(ranks: np.ndarray, gammas: np.ndarray, temperature: float, width: float = 0.0,
             lapse: float = 0.0, bonus: np.ndarray | None = None) -> np.ndarray:
    """``pi [K, M, A]`` from the expected ranks ``[K, M, A]`` of ``K`` decisions (NaN:
    unavailable): ``softmax(-rho / T + bonus)`` over each candidate's available actions
    (``bonus [K, A]``, e.g. an inertia term; default none), then, with ``width`` h > 0,
    each candidate's law is the mean of the searched candidates' laws weighted
    ``exp(-(gamma_i - gamma_i')^2 / (2 h^2))`` (a candidate without its own search gets
    its neighbours' law), then mixed with ``lapse`` epsilon of the uniform law over its
    available actions (over all available ones if it has none of its own). Without
    pooling a candidate without any available action gets a NaN row."""
    r = np.asarray(ranks, dtype=float)
    ok = np.isfinite(r)
    u = -np.nan_to_num(r) / temperature
    if bonus is not None:
        u = u + np.asarray(bonus, dtype=float)[:, None, :]
    top = np.max(np.where(ok, u, -np.inf), axis=2, keepdims=True)
    # shifted only where exp would under- or overflow: elsewhere the former softmax, bit for bit
    shift = np.where(np.isfinite(top) & ((top < -700) | (top > 700)), top, 0.0)
    pi = np.where(ok, np.exp(u - shift), 0.0)
    total = pi.sum(2, keepdims=True)
    pi = pi / np.where(total > 0, total, 1.0)
    have = ok.any(2)  # [K, M]
    if width > 0:
        g = np.asarray(gammas, dtype=float)
        w = np.exp(-0.5 * ((g[:, None] - g[None, :]) / width) ** 2)[None] * have[:, None, :]
        norm = w.sum(2)
        pi = np.einsum("kmn,kna->kma", w, pi) / np.where(norm > 0, norm, 1.0)[..., None]
        own = np.where(have[..., None], ok, ok.any(1, keepdims=True))
    else:
        own = ok
    if lapse > 0:
        pi = (1 - lapse) * pi + lapse * own / np.maximum(own.sum(2, keepdims=True), 1)
    return np.where(own.any(2, keepdims=True), pi, np.nan)


def observation_likelihood(pi: np.ndarray, match: np.ndarray) -> np.ndarray:
    """``p(o_k | gamma^i) [K, M]`` from the laws ``pi [K, M, A]`` (:func:`rank_law`; a NaN
    row: a candidate without a law) and the matches ``m [K, A]``: a candidate without a
    law gets the smallest likelihood of the others, and an observation where none has
    one carries no evidence (all ones)."""
    have = np.isfinite(pi).any(2)
    # a matrix product per observation, as the loop's estimator has always summed it (an
    # einsum sums in another order: the last bits differ, and a closed loop, which plans
    # with the estimate, then follows another path)
    lik = np.matmul(np.nan_to_num(pi), np.asarray(match, dtype=float)[..., None])[..., 0]
    low = np.min(np.where(have, lik, np.inf), axis=1, keepdims=True)
    return np.where(have, lik, np.where(np.isfinite(low), low, 1.0))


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

    @property
    def live(self) -> np.ndarray:
        """``[M]`` bool: the candidates still worth searching (see *Pruning*)."""
        return self.weights >= self.cfg.prune * self.weights.max()

    def policy(self, values: np.ndarray, se: np.ndarray | None = None) -> np.ndarray:
        """``pi [M, A]`` from ``R [M, A]`` and its standard errors (default 0: exact
        values): :func:`rank_law` of the expected ranks. NaN marks an unavailable
        action (probability 0); without pooling a row without any available action (a
        pruned candidate, or no safe action) gets NaN."""
        r = np.asarray(values, dtype=float)
        if r.ndim != 2 or r.shape[0] != len(self.gammas):
            raise ValueError("the action values need shape [candidates, actions]")
        s = np.zeros_like(r) if se is None else np.asarray(se, dtype=float)
        if s.shape != r.shape:
            raise ValueError("one standard error per action value is needed")
        law = self.cfg.rank
        return rank_law(expected_ranks(r, s)[None], self.gammas, law.temperature,
                        law.pool_width, law.lapse)[0]

    def likelihood(self, values: np.ndarray, actions, a_obs: float,
                   se: np.ndarray | None = None) -> np.ndarray:
        """``p(obs | gamma^i) [M]`` from the candidates' action values ``R [M, A]`` (and
        their standard errors); ``actions [A]``: the acceleration each action would have
        shown (the action set itself away from the speed bounds).
        :func:`observation_likelihood`: with pooling a pruned candidate has its
        neighbours' law; without it, the smallest likelihood of the others."""
        pi = self.policy(values, se)
        if pi.shape[1] != len(actions):
            raise ValueError("one action value per action is needed")
        return observation_likelihood(pi[None], self.match(actions, a_obs)[None])[0]

    def match(self, actions, a_obs: float) -> np.ndarray:
        """``m [A]`` (summing to 1): how well each action explains the observed
        acceleration ``a_obs``, ``actions [A]`` the accelerations they would have shown
        (*Matching* above)."""
        acts = np.asarray(actions, dtype=float)
        m = np.exp(-0.5 * ((a_obs - acts) / self.cfg.accel_sigma) ** 2)
        if m.sum() <= 0:  # far outside the action set: the nearest action
            m = (np.abs(a_obs - acts) == np.abs(a_obs - acts).min()).astype(float)
        return m / m.sum()

    def decision(self, stats) -> tuple[np.ndarray, np.ndarray, float]:
        """``(R [M, A], se [M, A], lambda)`` for every candidate from one search's
        :class:`planner.search.ActionStats` of the observed agent's first move (R is
        linear in gamma, so one search serves all candidates)."""
        m, a = len(self.gammas), len(stats.visits)
        values, se = np.full((m, a), np.nan), np.full((m, a), np.nan)
        for i, gamma in enumerate(self.gammas):
            values[i], se[i] = stats.values(float(gamma))
        return values, se, evidence(stats.ego, stats.ego_noise)

    def observe(self, decision, v_then: float, v_now: float, span: float, vmax: float,
                actions) -> float:
        """The update from the observed agent's speed ``v_then`` at the ``decision``
        (``(R, se, lambda)`` of a search, or a :class:`~planner.inference.LawDecision`)
        ``span`` seconds ago and ``v_now``: every action of ``actions`` read as the
        acceleration it would have shown (:func:`planner.game.advance` caps the
        speed), weighted by ``kappa lambda``; returns that weight."""
        shown = shown_accelerations(v_then, span, vmax, actions)
        a_obs = (v_now - v_then) / span
        if isinstance(decision, LawDecision):  # a law's pi [M, A] directly
            lik = observation_likelihood(decision.pi[None],
                                         self.match(shown, a_obs)[None])[0]
            lam = decision.lam
        else:
            values, se, lam = decision
            lik = self.likelihood(values, shown, a_obs, se)
        weight = self.cfg.weight(lam)
        self.update(lik, weight)
        return weight

    def update(self, likelihood: np.ndarray, weight: float = 1.0) -> float:
        """Multiplies in one observation's likelihood ``[M]`` raised to ``weight`` (in
        [0, 1]: ``kappa lambda``); returns the new estimate."""
        lik = np.asarray(likelihood, dtype=float)
        if lik.ndim == 0:
            raise ValueError("the likelihood needs one value per candidate")
        if lik.shape != self.gammas.shape or np.any(~np.isfinite(lik)) or np.any(lik < 0):
            raise ValueError("the likelihood needs one finite, non-negative value per candidate")
        if not 0 <= weight <= 1:
            raise ValueError(f"an observation's weight must be in [0, 1], got {weight}")
        if lik.max() > 0 and weight > 0:
            self.log_w = self.log_w + weight * np.log(np.maximum(lik, 1e-300))
            self.log_w -= self.log_w.max()
        return self.estimate
