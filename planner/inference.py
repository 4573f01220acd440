"""Online Bayesian inference of the opponent's courtesy gamma (paper Algorithm 3).

M candidates ``gamma^i`` carry weights ``w^i`` (the prior). Each observation updates
``w^i <- w^i p(obs | gamma^i)``, normalised; the estimate is the posterior mean.

**Observation.** The opponent's acceleration over the last ``window`` simulation steps,
``a_obs = (v_k - v_{k-r}) / (r dt)`` (speeds differentiated, so noisy), explained by the
opponent's decision at step ``k - r``. It is matched to the action set softly,
``m_j ∝ exp(-(a_obs - a_j)^2 / (2 sigma_a^2))``, so an observation between or outside
the actions (say -4 m/s^2) weighs the nearest actions instead of breaking the update.
With ``window = 1`` (the default) every step is explained by exactly one decision (the
opponent re-plans every step); a longer window averages the differentiated speed over
more steps, more robust to noisy speeds, with several re-plans in one observation.

**How R(U, gamma) is evaluated.** Courtesy must be identifiable: an opponent action's
reward has to include what it does to *both* agents over the horizon, otherwise the
courtesy term is the same for every opponent action and cancels. So for each candidate
the ego searches the opponent's own game (:mod:`planner.closed_loop`: the ego leads,
the opponent has the candidate gamma, knows the ego's gamma and is guided by a
prediction of the ego) from the decision state, with ``iterations`` iterations (default:
the planners' own budget), and ``R_j(gamma)`` is the opponent's mean searched reward
``Q^O / C`` of action ``j`` in the node where it makes its first move (below the ego
action that search extracts): ``j`` followed by the continuations the search found for
both agents, ``gamma R_egoism(opponent) + (1 - gamma) R_egoism(ego)``, a roll-out that
collides scoring 0. Actions the search found unsafe or never tried get probability 0.

**Likelihood** (maximum entropy, Eq. update probability, with a rationality
temperature): ``p(obs | gamma) = sum_j m_j pi_j(gamma)``, ``pi_j(gamma) ∝
exp(-rank_j(gamma) / T)``, where ``rank_j`` is 0 for the action with the highest
``R_j(gamma)``, 1 for the next, and so on. *Why ranks, not the raw values:* the
opponent's own egoism varies far more across its actions than the ego's, so the spread
of ``R_j(gamma)`` grows with gamma, and a softmax of the raw values with one
temperature makes a low gamma look like an indifferent, near-random driver (or a high
one like a hyper-rational one), whichever explains the data by sharpness rather than by
preference. We measured both failure modes on the contested synthetic scene (raw values:
the estimate drifts to 0.9 for a truly 0.2 opponent; values divided by their spread:
flat likelihoods). Ranks give every candidate the same rationality, so candidates are
told apart by which actions they prefer. ``T = 0.5`` (the second-ranked action is
``e^-2`` as likely as the first) was chosen on the synthetic scenes, not on real pairs.

*Ties.* ``rank_j`` counts the actions whose value beats ``R_j`` by more than ``tie``
(default 0.001, in the search's normalised reward units, where every return lies in
[0, 1]): actions closer than that are tied and equally likely. Without it, near-equal
actions were ranked by the search's own noise, and that noise became evidence: once
the interaction is over, the candidates' values of the opponent's best few actions
differ by a few 0.001, and estimates that had settled drifted off again seconds later.
The search's measured noise (the seed-to-seed standard deviation of ``R_j`` at 30,000
iterations on the synthetic contested scene) is 0.0007 (median) to 0.017 (90th
percentile, in the contested moments). **Known bias:** the tolerance is absolute, and a
courteous candidate's action values spread about gamma times as much as an egoist's
(its own egoism, which varies most across its actions, weighs gamma), so it ties a
courteous candidate's actions more often; an opponent speeding up after the
interaction then reads as more egoistic than it is. The larger the tolerance, the
larger the bias. History of the value: 0.02 against 0.005 was compared on six real
loops (the first six pairs of the closed-loop experiment; 0.02 also hid the differences
by which a courteous opponent shows itself while the two still interact), then 0.001
replaced 0.005 on the synthetic contested scene alone (5 seeds x 3 presets, 8 s: at
0.005 the estimate for a 0.2 opponent ended at 0.70-0.96 and for a 0.8 one at
0.98-1.00; at 0.001 they end at 0.37-0.46 and 0.83-0.91). A scale-free tie rule is
still to be found.

*Reachable accelerations.* A speed cannot fall below 0 (or rise above the limit): an
opponent standing still reads 0 m/s^2 whatever it braked with. The caller passes the
accelerations each action *would have shown* over the window (``(clip(v + a_j r dt, 0,
v_max) - v) / (r dt)``), and ``a_obs`` is matched against those, so a stopped
opponent's braking actions all explain the observation equally.

**Pruning.** A candidate whose weight falls below ``prune`` times the largest is not
searched any more (its likelihood is then the smallest of the searched candidates', so
it never gains): the searches cost ``M x iterations`` per step, and a dead candidate
cannot come back anyway at these likelihood ratios.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data.errors import DataError

from .config import PlannerConfig
from .search import Tree


@dataclass(frozen=True)
class InferenceConfig:
    candidates: tuple[float, ...] = tuple(np.round(np.linspace(0.0, 1.0, 11), 2))
    prior: tuple[float, ...] | None = None  # uniform
    window: int = 1
    temperature: float = 0.5
    accel_sigma: float = 0.5
    iterations: int | None = None  # None: the planners' own budget
    prune: float = 1e-4
    tie: float = 0.001

    def __post_init__(self) -> None:
        c = np.asarray(self.candidates, dtype=float)
        if len(c) < 2 or np.any((c < 0) | (c > 1)):
            raise DataError("gamma candidates: at least two values in [0, 1]")
        if self.prior is not None and (len(self.prior) != len(c) or min(self.prior) < 0
                                       or sum(self.prior) <= 0):
            raise DataError("the prior needs one non-negative weight per candidate")
        if not (self.window >= 1 and self.temperature > 0 and self.accel_sigma > 0):
            raise DataError("window >= 1, temperature > 0 and accel_sigma > 0 are required")
        if not ((self.iterations is None or self.iterations >= 1) and 0 <= self.prune < 1):
            raise DataError("iterations >= 1 (or None) and 0 <= prune < 1 are required")
        if not 0 <= self.tie < 1:
            raise DataError("the tie tolerance must be in [0, 1)")


def opponent_values(tree: Tree, cfg: PlannerConfig, ego_first: int) -> np.ndarray:
    """``R [A]``: the opponent's mean searched reward of each of its first actions, in
    the node below the ego's first action ``ego_first`` (an action index); NaN for
    actions the search found unsafe or never tried (all NaN if that node is missing)."""
    a = tree.arrays
    out = np.full(cfg.n_actions, np.nan)
    if ego_first < 0:  # no safe plan: no first move to explain
        return out
    node = a["child"][0, ego_first]
    if node < 0 or a["dead"][node]:
        return out
    for j, c in enumerate(a["child"][node]):
        if c >= 0 and not a["dead"][c] and a["visits"][c] > 0:
            out[j] = a["q"][c, 1] / a["visits"][c]
    return out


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

    def policy(self, values: np.ndarray) -> np.ndarray:
        """``pi [M, A]`` from ``R [M, A]``: softmax of minus the rank over ``T`` (the rank
        of ``j``: how many actions beat ``R_j`` by more than ``tie``). NaN marks an
        unavailable action (probability 0); a row without any available action (a pruned
        candidate, or no safe action) gets NaN."""
        r = np.asarray(values, dtype=float)
        if r.ndim != 2 or r.shape[0] != len(self.gammas):
            raise DataError("the action values need shape [candidates, actions]")
        ok = np.isfinite(r)
        filled = np.where(ok, r, -np.inf)
        rank = (filled[:, None, :] > filled[:, :, None] + self.cfg.tie).sum(2)
        pi = np.where(ok, np.exp(-rank / self.cfg.temperature), 0.0)
        total = pi.sum(1, keepdims=True)
        return np.where(total > 0, pi / np.where(total > 0, total, 1.0), np.nan)

    def likelihood(self, values: np.ndarray, actions, a_obs: float) -> np.ndarray:
        """``p(obs | gamma^i) [M]`` from the candidates' action values ``R [M, A]``;
        ``actions [A]``: the acceleration each action would have shown (see *Reachable
        accelerations*; the action set itself away from the speed bounds). Candidates
        without values (pruned) get the smallest likelihood of the others; if no
        candidate has values the observation carries no evidence (all ones)."""
        pi = self.policy(values)
        acts = np.asarray(actions, dtype=float)
        if pi.shape[1] != len(acts):
            raise DataError("one action value per action is needed")
        m = np.exp(-0.5 * ((a_obs - acts) / self.cfg.accel_sigma) ** 2)
        if m.sum() <= 0:  # far outside the action set: the nearest action
            m = (np.abs(a_obs - acts) == np.abs(a_obs - acts).min()).astype(float)
        lik = pi @ (m / m.sum())
        have = np.isfinite(lik)
        if not have.any():
            return np.ones(len(self.gammas))
        return np.where(have, lik, lik[have].min())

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
