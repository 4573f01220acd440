"""``phmcts evaluate-law``: the learned law against the search law, on loops never trained on.

**Law jobs** (a contested pair, a preset): the closed loop with the learned law for
``until`` seconds; at each of its states ``k`` (the opponent's game, :class:`GameState`):

* the *reference* law ``P_gamma,k``: ``draws`` searches of the opponent's own game per
  gamma of ``gammas`` (the truth added), their first actions counted (what ``experiment
  identifiability`` computes), smoothed by half a draw per action;
* the *learned* law ``pi_theta(. | x_k, gamma, gamma_E)``, one batched call;
* the *search* law, today's default: one search of the opponent's game at the loop's
  estimate, every gamma's values read from it (``R`` is linear in gamma), ranked and
  softened with ``T = 0.3`` (:func:`planner.inference.inference.rank_law`).

Per law: ``kl_to_reference`` ``KL(P_gamma,k || pi_gamma,k)`` (the law floored at 1e-6),
mean over states and gammas; ``nats_per_observation`` ``-log p(o_k | gamma_truth)`` on
the simulated opponent's actions, with the inference's own matching; ``agreement``,
how often the law's likeliest action at the truth is the one taken; and its evidence by
``until``, ``sum_k log p(o_k | truth) / p(o_k | gamma)``, beside the ideal observer's
(the reference laws) on the same actions.

**Calibration jobs** (simulation-based calibration): loops whose true gammas are drawn
from the inference's prior (uniform over the candidates), the learned law inferring; at
``at_s`` seconds the truth's randomised rank in the posterior, ``u = P(gamma < truth) +
U P(gamma = truth)``, is uniform on [0, 1] when the posterior is calibrated.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

FLOOR = 1e-6


def _floored(p: np.ndarray) -> np.ndarray:
    p = np.maximum(np.nan_to_num(p), FLOOR)
    return p / p.sum(-1, keepdims=True)


def search_law(state, cfg, est, estimate: float, iterations: int, seed: int) -> np.ndarray:
    """``pi [G, A]``: today's default law at the gammas of ``est`` (a
    :class:`~planner.inference.GammaEstimator` with the default law) from one search at
    ``estimate``, read as the loop's inference reads it (``decision``, ``policy``)."""
    from planner.inference.law import first_move
    stats = first_move(state.ego, replace(state.opponent, gamma=estimate), cfg, state.ranges,
                       iterations, seed, state.obstacles, state.t_root)[1]
    values, se, _ = est.decision(stats)
    pi = est.policy(values, se)
    return np.where(np.isfinite(pi), pi, 1.0 / cfg.n_actions)


def reference_counts(state, cfg, gammas, draws: int, iterations: int) -> np.ndarray:
    """``[G, A]``: the opponent's first actions over ``draws`` seeds per gamma."""
    from planner.inference.law import first_move
    counts = np.zeros((len(gammas), cfg.n_actions))
    for i, g in enumerate(gammas):
        for d in range(draws):
            j, _ = first_move(state.ego, replace(state.opponent, gamma=g), cfg, state.ranges,
                              iterations, 7_000_003 + 1000 * state.k + d, state.obstacles,
                              state.t_root)
            counts[i, j] += 1
    return counts


def _match(est, cfg, v: float, vmax: float, action: int) -> np.ndarray:
    from planner.inference.inference import shown_accelerations
    shown = shown_accelerations(v, 0.1, vmax, cfg.actions)
    return est.match(shown, shown[action])


def run_law_job(job: dict) -> dict:
    """One law job (module docstring): per state the three laws at the gammas, the
    match of the action taken; the per-loop sums."""
    from planner.loop.closed_loop import SimConfig
    from planner.game.config import PlannerConfig
    from planner.inference.inference import GammaEstimator, InferenceConfig

    from ..wiring import adapters
    from ..wiring.loops import run_loop
    t0 = time.perf_counter()
    cfg, law = PlannerConfig(), adapters.opponent_law(job["law"])
    gammas = sorted(set(job["gammas"]) | {job["gamma_opponent"]})
    at = GammaEstimator(InferenceConfig(candidates=tuple(gammas)))  # the search law there
    truth = gammas.index(job["gamma_opponent"])
    grid = np.asarray(InferenceConfig().candidates, dtype=float)
    per = {"learned": [], "search": [], "reference": [], "match": [], "action": []}

    def on_state(state):
        if state.k * 0.1 >= job["until_s"] - 1e-9:
            return
        est = float(state.weights @ grid)
        ref = reference_counts(state, cfg, gammas, job["draws"], job["iterations"]) + 0.5
        per["reference"].append(ref / ref.sum(1, keepdims=True))
        per["learned"].append(law(state.features, np.asarray(gammas), state.ego.gamma))
        per["search"].append(search_law(state, cfg, at, est, job["iterations"],
                                        job["seed"] * 1_000_003 + 500_000 + state.k))
        per["match"].append(_match(at, cfg, state.opponent.v0, state.opponent.vmax,
                                   state.action))
        per["action"].append(state.action)

    sim = SimConfig(duration_s=job["until_s"], iterations=job["iterations"],
                    inference=InferenceConfig(law="learned"))
    run = run_loop(job, sim, "learned", law=law, on_state=on_state)
    arr = {k: np.asarray(v) for k, v in per.items()}
    return {k: job[k] for k in ("pair_index", "preset", "gamma_opponent")} | {
        "gammas": gammas, "truth": truth, "steps": len(arr["action"]),
        "scores": law_scores(arr, truth), "wall_time_s": time.perf_counter() - t0,
        "loop_wall_s": run.wall_s}


def law_scores(arr: dict, truth: int) -> dict:
    """Per law (and the reference's own): KL sums, nats and agreement counts, and the
    evidence for the truth against every gamma (sums over the loop's states)."""
    ref = arr["reference"]  # [K, G, A]
    out = {}
    for name in ("learned", "search", "reference"):
        pi = _floored(arr[name])
        lik = np.einsum("kga,ka->kg", pi, arr["match"])  # p(o_k | gamma)
        kl = (ref * np.log(ref / pi)).sum(2)  # [K, G]
        best = np.argmax(pi[:, truth], axis=1) == arr["action"]
        llr = (np.log(lik[:, truth])[:, None] - np.log(lik)).sum(0)  # [G]
        out[name] = {"kl_sum": float(kl.sum()), "kl_n": int(kl.size),
                     "nats_sum": float(-np.log(lik[:, truth]).sum()),
                     "agree": int(best.sum()), "evidence": [round(float(v), 4) for v in llr]}
    return out


def run_sbc_job(job: dict) -> dict:
    """One calibration loop: the truth's randomised rank in the posterior at each time
    of ``at_s`` (the last step where the loop ended earlier)."""
    from planner.loop.closed_loop import SimConfig
    from planner.inference.inference import InferenceConfig

    from ..wiring import adapters
    from ..wiring.loops import run_loop
    law = adapters.opponent_law(job["law"])
    grid = np.asarray(InferenceConfig().candidates, dtype=float)
    seen = {}

    def on_state(state):
        seen[state.k] = state.weights

    sim = SimConfig(duration_s=max(job["at_s"]) + 0.1, iterations=job["iterations"],
                    inference=InferenceConfig(law="learned"))
    run_loop(job, sim, "learned", law=law, on_state=on_state)
    rng = np.random.default_rng(job["seed"])
    truth = int(np.argmin(np.abs(grid - job["gamma_opponent"])))
    ranks = []
    for t in job["at_s"]:
        w = seen[min(int(round(t / 0.1)), max(seen))]
        ranks.append(float(w[:truth].sum() + rng.uniform() * w[truth]))
    return {"pair_index": job["pair_index"], "gamma_ego": job["gamma_ego"],
            "gamma_opponent": job["gamma_opponent"], "u": ranks}


def sbc_summary(records: list[dict], at_s: list[float], bins: int = 5) -> dict:
    """Per time: the histogram of ``u`` over ``bins`` equal bins, the chi-square and the
    Kolmogorov-Smirnov p-values against uniform."""
    from scipy import stats
    out = {}
    for i, t in enumerate(at_s):
        u = np.array([r["u"][i] for r in records])
        hist = np.histogram(u, bins=bins, range=(0, 1))[0]
        out[f"{t:g}"] = {"n": int(len(u)), "histogram": hist.tolist(),
                         "chi2_p": round(float(stats.chisquare(hist).pvalue), 4),
                         "ks_p": round(float(stats.kstest(u, "uniform").pvalue), 4),
                         "mean_u": round(float(u.mean()), 4)}
    return out
