"""The law's analysis over recorded observations (``experiment opponent-model``): its
likelihood, maximum-likelihood fits, posterior replays and evidence sums.

A record holds one loop's observations: ``ranks [K, M, A]`` (the candidates' expected
ranks, NaN: unavailable), ``match [K, A]``, ``lambda [K]``, ``actions [K]`` (the
opponent's), ``gammas [M]``, ``gamma_opponent`` and ``sim_dt``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from .closed_loop import BY_S, TOL  # the belief criterion: within TOL from BY_S s on


def law_likelihood(ranks: np.ndarray, match: np.ndarray, temperature: float,
                   inertia: float = 0.0, prev: np.ndarray | None = None) -> np.ndarray:
    """``p(o_k | gamma^i) [K, M]`` of ``K`` observations from the expected ranks ``[K, M,
    A]`` (NaN: unavailable), the matches ``m [K, A]`` and, with ``inertia``, the previous
    actions ``prev [K]`` (-1: none). A candidate without any available action gets the
    smallest likelihood of the others (all ones if none has one), as
    :meth:`planner.inference.GammaEstimator.likelihood`."""
    r = np.asarray(ranks, dtype=float)
    ok = np.isfinite(r)
    u = -np.nan_to_num(r) / temperature
    if inertia and prev is not None:
        rep = np.zeros(r.shape[::2])  # [K, A]
        k = np.flatnonzero(np.asarray(prev) >= 0)
        rep[k, np.asarray(prev)[k]] = inertia
        u = u + rep[:, None, :]
    u = np.where(ok, u, -np.inf)
    top = np.max(np.where(ok, u, -1e300), axis=2, keepdims=True)
    pi = np.where(ok, np.exp(u - top), 0.0)
    total = pi.sum(2, keepdims=True)
    pi = pi / np.where(total > 0, total, 1.0)
    lik = np.einsum("kma,ka->km", pi, np.asarray(match, dtype=float))
    lik = np.where(ok.any(2), lik, np.nan)
    low = np.nanmin(np.where(np.isfinite(lik), lik, np.nan), axis=1, keepdims=True) \
        if np.isfinite(lik).any() else np.ones((len(lik), 1))
    low = np.where(np.isfinite(low), low, 1.0)
    return np.where(np.isfinite(lik), lik, low)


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


def nll(records: list[dict], temperature: float, inertia: float = 0.0) -> float:
    """Nats per observation of the actions taken under the law at the true gamma."""
    ranks, match, prev, truth, _ = stack(records)
    lik = law_likelihood(ranks, match, temperature, inertia, prev)
    return float(-np.mean(np.log(np.maximum(lik[np.arange(len(truth)), truth], 1e-300))))


def fit(records: list[dict], with_inertia: bool) -> dict:
    """Maximum-likelihood ``temperature`` (and ``inertia``) at the truth."""
    def f(x):
        return nll(records, float(np.exp(x[0])), float(x[1]) if with_inertia else 0.0)
    x0 = [np.log(0.5), 0.5] if with_inertia else [np.log(0.5)]
    res = minimize(f, x0, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-5})
    return {"temperature": float(np.exp(res.x[0])),
            "inertia": float(res.x[1]) if with_inertia else 0.0}


def replay(record: dict, temperature: float, inertia: float = 0.0) -> np.ndarray:
    """``[K + 1]`` the posterior mean from the prior on, re-run on one loop's decisions
    under a law, each observation weighted ``kappa lambda`` as in the loop."""
    from planner.inference import GammaEstimator
    est = GammaEstimator()
    prev = np.array([-1] + record["actions"][:-1])
    lik = law_likelihood(np.array(record["ranks"], dtype=float), np.array(record["match"]),
                         temperature, inertia, prev)
    out = [est.estimate]
    for row, lam in zip(lik, record["lambda"]):
        out.append(est.update(row, est.cfg.weight(lam)))
    return np.array(out)


def criteria(record: dict, estimate: np.ndarray) -> dict:
    """The belief criteria of an estimate ``[K + 1]`` of the record's loop: whether it
    stays within ``TOL`` from ``BY_S`` s or earlier, its error then and at the end."""
    from planner.sim_record import converged_at
    t = np.arange(len(estimate)) * record["sim_dt"]
    at = converged_at(t, estimate, record["gamma_opponent"], TOL)
    k = min(int(round(BY_S / record["sim_dt"])), len(estimate) - 1)
    err = np.abs(estimate - record["gamma_opponent"])
    return {"staying": at is not None and at <= BY_S + 1e-9, "error_by": float(err[k]),
            "error_end": float(err[-1])}


def evidence(ranks, match, lam, gammas, truth: float, against, temperature: float) -> dict:
    """``{gamma: (weighted, raw)}``: the log likelihood ratio [nats] for the candidate
    nearest ``truth`` against each of ``against`` (nearest of ``gammas [M]``), summed over
    the observations of ``ranks [K, M, A]``, ``match [K, A]``: weighted ``kappa lambda``
    (``lam [K]``) as the loop weighs them, and unweighted (compare ``experiment
    identifiability``'s *realised* column: the ideal observer's)."""
    from planner.inference import InferenceConfig
    gammas = np.asarray(gammas)
    lik = law_likelihood(np.array(ranks, dtype=float), np.array(match), temperature)
    log = np.log(np.maximum(lik, 1e-300))
    cfg = InferenceConfig()
    w = np.array([cfg.weight(x) for x in lam], dtype=float)
    i = int(np.argmin(np.abs(gammas - truth)))
    out = {}
    for g in against:
        j = int(np.argmin(np.abs(gammas - g)))
        out[g] = (float(w @ (log[:, i] - log[:, j])), float(np.sum(log[:, i] - log[:, j])))
    return out
