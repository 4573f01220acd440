"""The law's analysis over recorded observations (``experiment opponent-model``): its
likelihood, maximum-likelihood fits, posterior replays and evidence sums.

A record holds one loop's observations: ``ranks [K, M, A]`` (the candidates' expected
ranks, NaN: unavailable), ``match [K, A]``, ``lambda [K]``, ``actions [K]`` (the
opponent's), ``gammas [M]``, ``gamma_opponent`` and ``sim_dt``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import minimize

from planner.game.config import BELIEF_BY_S, BELIEF_TOL  # the belief criterion


class Law(NamedTuple):
    """The law's parameters (:func:`planner.inference.inference.rank_law`): rationality ``T``,
    an ``inertia`` bonus for repeating the previous action, the ``pool_width`` h over
    the candidates and the ``lapse`` epsilon."""

    temperature: float
    inertia: float = 0.0
    pool_width: float = 0.0
    lapse: float = 0.0


FITS = {"fitted": ("temperature",), "fitted-inertia": ("temperature", "inertia"),
        "fitted-pooled": ("temperature", "pool_width", "lapse")}  # free parameters
# the fit's coordinates (log T, c, log h, logit epsilon) and where it starts
_TO = {"temperature": np.log, "inertia": float, "pool_width": np.log,
       "lapse": lambda e: np.log(e / (1 - e))}
_FROM = {"temperature": np.exp, "inertia": float, "pool_width": np.exp,
         "lapse": lambda x: 1 / (1 + np.exp(-x))}
_START = Law(0.3, 0.5, 0.05, 1 / (1 + np.exp(4.0)))


def law_likelihood(ranks: np.ndarray, match: np.ndarray, law: Law, gammas=None,
                   prev: np.ndarray | None = None) -> np.ndarray:
    """``p(o_k | gamma^i) [K, M]`` of ``K`` observations from the expected ranks ``[K, M,
    A]`` (NaN: unavailable), the matches ``m [K, A]``, the candidates ``gammas [M]``
    (needed to pool) and, with ``law.inertia``, the previous actions ``prev [K]`` (-1:
    none): :func:`planner.inference.inference.rank_law` and
    :func:`planner.inference.inference.observation_likelihood`, as the loop's estimator."""
    from planner.inference.inference import observation_likelihood, rank_law
    r = np.asarray(ranks, dtype=float)
    bonus = None
    if law.inertia and prev is not None:
        bonus = np.zeros(r.shape[::2])  # [K, A]
        k = np.flatnonzero(np.asarray(prev) >= 0)
        bonus[k, np.asarray(prev)[k]] = law.inertia
    g = np.zeros(r.shape[1]) if gammas is None else np.asarray(gammas, dtype=float)
    return observation_likelihood(rank_law(r, g, law.temperature, law.pool_width,
                                           law.lapse, bonus), match)


def stack(records: list[dict]):
    """``(ranks [K, M, A], match [K, A], prev [K], truth [K], gammas [M])`` of all the
    records' observations."""
    gammas = np.asarray(records[0]["gammas"])
    ranks, match, prev, truth = [], [], [], []
    for r in records:
        ranks += r["ranks"]
        match += r["match"]
        prev += [-1] + r["actions"][:-1]
        truth += [int(np.argmin(np.abs(gammas - r["gamma_opponent"])))] * len(r["actions"])
    return (np.array(ranks, dtype=float), np.array(match), np.array(prev), np.array(truth),
            gammas)


def nll(records: list[dict], law: Law) -> float:
    """Nats per observation of the actions taken under the law at the true gamma."""
    ranks, match, prev, truth, gammas = stack(records)
    lik = law_likelihood(ranks, match, law, gammas, prev)
    return float(-np.mean(np.log(np.maximum(lik[np.arange(len(truth)), truth], 1e-300))))


def fit(records: list[dict], free: tuple[str, ...]) -> Law:
    """The maximum-likelihood law at the truth over the parameters ``free`` (the others
    at their defaults: no inertia, no pooling, no lapse)."""
    def law(x):
        return Law(**{k: float(_FROM[k](v)) for k, v in zip(free, x)})

    x0 = [float(_TO[k](getattr(_START, k))) for k in free]
    res = minimize(lambda x: nll(records, law(x)), x0, method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-5})
    return law(res.x)


def record_likelihood(record: dict, law: Law) -> np.ndarray:
    """``p(o_k | gamma^i) [K, M]`` of one loop's observations under a law (each
    observation's previous action from the record, for the inertia term)."""
    prev = np.array([-1] + record["actions"][:-1])
    return law_likelihood(np.array(record["ranks"], dtype=float), np.array(record["match"]),
                          law, record["gammas"], prev)


def replay(record: dict, law: Law) -> np.ndarray:
    """``[K + 1]`` the posterior mean from the prior on, re-run on one loop's decisions
    under a law, each observation weighted ``kappa lambda`` as in the loop."""
    from planner.inference.inference import GammaEstimator
    est = GammaEstimator()
    out = [est.estimate]
    for row, lam in zip(record_likelihood(record, law), record["lambda"]):
        out.append(est.update(row, est.cfg.weight(lam)))
    return np.array(out)


def criteria(record: dict, estimate: np.ndarray) -> dict:
    """The belief criteria of an estimate ``[K + 1]`` of the record's loop: whether it
    stays within ``BELIEF_TOL`` from ``BELIEF_BY_S`` s or earlier, its error then and at the end."""
    from planner.loop.sim_record import converged_at
    t = np.arange(len(estimate)) * record["sim_dt"]
    at = converged_at(t, estimate, record["gamma_opponent"], BELIEF_TOL)
    k = min(int(round(BELIEF_BY_S / record["sim_dt"])), len(estimate) - 1)
    err = np.abs(estimate - record["gamma_opponent"])
    return {"staying": at is not None and at <= BELIEF_BY_S + 1e-9, "error_by": float(err[k]),
            "error_end": float(err[-1])}


def evidence(ranks, match, lam, gammas, truth: float, against, law: Law) -> dict:
    """``{gamma: (weighted, raw)}``: the log likelihood ratio [nats] for the candidate
    nearest ``truth`` against each of ``against`` (nearest of ``gammas [M]``), summed over
    the observations of ``ranks [K, M, A]``, ``match [K, A]``: weighted ``kappa lambda``
    (``lam [K]``) as the loop weighs them, and unweighted (compare ``experiment
    identifiability``'s *realised* column: the ideal observer's)."""
    from planner.inference.inference import InferenceConfig
    gammas = np.asarray(gammas)
    lik = law_likelihood(np.array(ranks, dtype=float), np.array(match), law, gammas)
    log = np.log(np.maximum(lik, 1e-300))
    cfg = InferenceConfig()
    w = np.array([cfg.weight(x) for x in lam], dtype=float)
    i = int(np.argmin(np.abs(gammas - truth)))
    out = {}
    for g in against:
        j = int(np.argmin(np.abs(gammas - g)))
        out[g] = (float(w @ (log[:, i] - log[:, j])), float(np.sum(log[:, i] - log[:, j])))
    return out
