"""``phmcts experiment opponent-model``: how well the inference's law predicts the opponent.

The loop's inference (:mod:`planner.inference`) scores each observed opponent action
with the law ``pi_j(gamma) ∝ exp(-rho_j(gamma) / T)`` over the expected ranks ``rho`` of
one search's action values. This experiment runs the closed loop of ``closed-loop`` on
contested pairs, by default of the **training** files (so that a law fitted here is never
fitted on the evaluation pairs), and records every observation through the loop's
observer: the candidates' expected ranks ``[M, A]``, how well each action matches the
observed acceleration ``m [A]``, the evidence weight ``lambda`` and the action the
opponent took. From these:

* **Fit at the truth**, in nats per observation, ``-mean_k log p(o_k | gamma_true)``:

  - ``loop``: the loop's law (its ``T``);
  - ``fitted``: ``T`` by maximum likelihood;
  - ``fitted-inertia``: ``pi_j ∝ exp(-rho_j / T + c [j = a_{k-1}])``, ``T`` and ``c`` by
    maximum likelihood. The inertia term (the opponent repeats its previous action) does
    not depend on gamma: it changes only how much an observation tells.

* **Agreement**:
  - ``law best``: how often the opponent took the law's best action at its true gamma;
  - ``second search``: how often a second search of the opponent's own game (its true
    gamma, the ranges it planned with, another seed) chose the action it took. That is
    the ceiling for any rule that reads one search.

* **Replays**: the posterior re-run on the recorded decisions under each law (``kappa``
  and ``lambda`` as in the loop), with the loop's belief criteria: within 0.1 of the
  truth from 1.5 s or earlier to the end, and the error at 1.5 s and at the end. A replay
  keeps the loop's searches, which were made at the loop's own estimate. So it is exact
  for the loop's law (tested) and an approximation for the others.

Learned heuristic only, like ``identifiability``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from ..vocabulary import PRESETS, budget
from .closed_loop import BY_S, TOL, add_contest_args, contested_pairs, loop_budget, run_loop
from .common import pair_settings
from .identifiability import opponent_view

HELP = "how well the inference's law predicts the opponent; its rationality fitted by ML"
QUICK_HELP = "1 pair, 1 seed, 1 s loops of 2,000 iterations"
DEFAULT_PAIRS = 12
DEFAULT_SPLIT = "train"
TIMING_KEYS = ("wall_time_s",)
PRESETS_DEFAULT = "courteous-opponent,both-egoistic"
LAWS = ("loop", "fitted", "fitted-inertia")
AGAINST = (0.0, 0.2, 0.5, 0.8, 1.0)  # the gammas identifiability compares with


def add_args(p, positive_int) -> None:
    p.add_argument("--presets", default=PRESETS_DEFAULT, help="comma list of presets")
    p.add_argument("--duration", type=float, default=8.0, metavar="S", help="loop length")
    p.add_argument("--iterations", type=budget, default=30000, help="per plan")
    add_contest_args(p)


def build(args) -> tuple[dict, list[dict]]:
    presets, duration, its = loop_budget(args, 1, 1.0)
    pairs = contested_pairs(args)
    settings = pair_settings(args, args.pairs, pairs) | {
        "presets": presets, "duration_s": duration, "iterations": its,
        "max_gap_s": args.max_gap}
    jobs = [{"pair": p, "pair_index": i, "seed": s, "preset": name, "data_root":
             args.data_root, "checkpoint": args.checkpoint, "duration_s": duration,
             "iterations": its}
            for i, p in enumerate(pairs) for s in range(args.seeds) for name in presets]
    return settings, jobs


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


def _stack(records: list[dict]):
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
    ranks, match, prev, truth, _ = _stack(records)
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
    kappa = min(1.0, est.cfg.window / est.cfg.run_length)
    out = [est.estimate]
    for row, lam in zip(lik, record["lambda"]):
        out.append(est.update(row, kappa * lam if est.cfg.evidence_weight else kappa))
    return np.array(out)


def _criteria(record: dict, estimate: np.ndarray) -> dict:
    from planner.sim_record import converged_at
    t = np.arange(len(estimate)) * record["sim_dt"]
    at = converged_at(t, estimate, record["gamma_opponent"], TOL)
    k = min(int(round(BY_S / record["sim_dt"])), len(estimate) - 1)
    err = np.abs(estimate - record["gamma_opponent"])
    return {"staying": at is not None and at <= BY_S + 1e-9, "error_by": float(err[k]),
            "error_end": float(err[-1])}


def run_job(job: dict) -> dict:
    import time

    from planner.closed_loop import SimConfig
    from planner.config import PlannerConfig
    from planner.inference import GammaEstimator, expected_ranks, shown_accelerations
    from planner.loop_traffic import TrafficSeen
    from planner.plan import plan
    t0 = time.perf_counter()
    cfg, sim = PlannerConfig(), SimConfig(duration_s=job["duration_s"],
                                          iterations=job["iterations"])
    est = GammaEstimator(sim.inference)
    rows = {"ranks": [], "lambda": [], "actions": []}
    speeds = []

    def observer(k, decision, v_then, v_now, action):
        values, se, lam = decision
        rows["ranks"].append([[round(float(x), 6) if np.isfinite(x) else None for x in row]
                              for row in expected_ranks(values, se)])
        rows["lambda"].append(round(float(lam), 6))
        rows["actions"].append(int(action))
        speeds.append((v_then, v_now))

    res, _, _, agents, h, _, traffic = run_loop(job, sim, "learned", observer)
    span = sim.inference.window * sim.sim_dt
    rows["match"] = [np.round(est.match(shown_accelerations(v0, span, agents[1].vmax,
                                                            cfg.actions),
                                        (v1 - v0) / span), 8).tolist() for v0, v1 in speeds]
    seen = TrafficSeen(traffic)
    again = []
    for k in range(len(rows["actions"])):  # a second search of the opponent's own game
        e, o, ranges = opponent_view(res, h, agents, cfg, k)
        first = plan(e, o, cfg, "ph-mcts", ranges, "heuristic", job["iterations"],
                     9_000_011 + 1000 * k, obstacles=seen.at(k),
                     t_root=float(res.t[k])).opponent_actions[0]
        again.append(int(cfg.actions.index(first)))
    return {k: job[k] for k in ("pair_index", "seed", "preset")} | {
        "gamma_opponent": PRESETS[job["preset"]][1], "gammas": est.gammas.tolist(),
        "sim_dt": sim.sim_dt, "loop_estimate": [round(float(x), 6) for x in res.gamma_estimate],
        **rows, "second_search": again,
        "wall_time_s": time.perf_counter() - t0}


def _records(records: list[dict]) -> list[dict]:
    """The records with their ranks as floats (None back to NaN)."""
    return [r | {"ranks": [[[np.nan if x is None else x for x in row] for row in obs]
                           for obs in r["ranks"]]} for r in records if r["actions"]]


def evidence_by(record: dict, temperature: float, against: list[float]) -> dict:
    """``{gamma: (weighted, raw)}``: the log likelihood ratio [nats] for the truth against
    each gamma of ``against`` that the loop's law gathered from the observations before
    ``BY_S``, weighted ``kappa lambda`` as the loop weighs them, and unweighted (compare
    ``experiment identifiability``'s *realised* column: the ideal observer's)."""
    from planner.inference import InferenceConfig
    gammas = np.asarray(record["gammas"])
    n = int(round(BY_S / record["sim_dt"]))
    lik = law_likelihood(np.array(record["ranks"][:n], dtype=float),
                         np.array(record["match"][:n]), temperature)
    log = np.log(np.maximum(lik, 1e-300))
    cfg = InferenceConfig()
    w = min(1.0, cfg.window / cfg.run_length) * np.asarray(record["lambda"][:n])
    i = int(np.argmin(np.abs(gammas - record["gamma_opponent"])))
    out = {}
    for g in against:
        j = int(np.argmin(np.abs(gammas - g)))
        out[g] = (float(w @ (log[:, i] - log[:, j])), float(np.sum(log[:, i] - log[:, j])))
    return out


def _evidence_summary(recs: list[dict], presets: list[str]) -> dict:
    from planner.inference import InferenceConfig
    out = {}
    for preset in presets:
        rows = [evidence_by(r, InferenceConfig().temperature, list(AGAINST))
                for r in recs if r["preset"] == preset]
        if rows:
            out[preset] = {str(g): {"weighted_median": float(np.median([x[g][0] for x in rows])),
                                    "raw_median": float(np.median([x[g][1] for x in rows]))}
                           for g in AGAINST}
    return out


def aggregate(records: list[dict], settings: dict) -> dict:
    from planner.inference import InferenceConfig
    recs = _records(records)
    if not recs:
        return {"observations": 0, "laws": {}, "agreement": {}}
    ranks, _, _, truth, _ = _stack(recs)
    acts = np.concatenate([r["actions"] for r in recs])
    best = np.nanargmin(np.where(np.isfinite(ranks[np.arange(len(truth)), truth]),
                                 ranks[np.arange(len(truth)), truth], np.inf), axis=1)
    again = np.concatenate([r["second_search"] for r in recs])
    params = {"loop": {"temperature": InferenceConfig().temperature, "inertia": 0.0},
              "fitted": fit(recs, False), "fitted-inertia": fit(recs, True)}
    laws = {}
    for name, p in params.items():
        by = {}
        for preset in settings["presets"]:
            rows = [_criteria(r, replay(r, p["temperature"], p["inertia"]))
                    for r in recs if r["preset"] == preset]
            if rows:
                by[preset] = {"runs": len(rows), "staying": sum(x["staying"] for x in rows),
                              "error_by_mean": float(np.mean([x["error_by"] for x in rows])),
                              "error_end_mean": float(np.mean([x["error_end"] for x in rows]))}
        laws[name] = p | {"nll": nll(recs, p["temperature"], p["inertia"]), "replay": by}
    return {"observations": int(len(acts)), "laws": laws,
            "evidence_by": _evidence_summary(recs, settings["presets"]),
            "agreement": {"law_best": float(np.mean(best == acts)),
                          "second_search": float(np.mean(again == acts))}}


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"], doc["settings"]
    lines = ["# How well the inference's law predicts the opponent", "",
             f"Command: `{doc['command']}`", "",
             f"{st['n_pairs']} contested pairs of {st['scenario']} ({st['split']} files) x "
             f"{st['seeds']} seeds, {st['duration_s']} s loops of {st['iterations']} "
             f"iterations per plan; {s['observations']} observations.", "",
             "| law | T | inertia | nats per observation at the truth | " + " | ".join(
                 f"{p}: staying within {TOL} from <= {BY_S} s | {p}: error at {BY_S} s / end"
                 for p in st["presets"]) + " |",
             "| --- | --- | --- | --- | " + " | ".join("--- | ---" for _ in st["presets"]) + " |"]
    for name in [n for n in LAWS if n in s["laws"]]:
        law, cells = s["laws"][name], []
        for p in st["presets"]:
            r = law["replay"].get(p)
            cells += ["" , ""] if r is None else [
                f"{r['staying']}/{r['runs']}",
                f"{r['error_by_mean']:.3f} / {r['error_end_mean']:.3f}"]
        lines.append(f"| {name} | {law['temperature']:.3f} | {law['inertia']:.3f} | "
                     f"{law['nll']:.4f} | " + " | ".join(cells) + " |")
    if s.get("evidence_by"):
        lines += ["", f"The loop's evidence by {BY_S} s: the log likelihood ratio [nats] for the "
                      "truth against each gamma, median over loops, weighted kappa lambda as "
                      "the loop weighs it (unweighted in brackets; `experiment identifiability`"
                      "'s *realised* column is the ideal observer's):", "",
                  "| preset | " + " | ".join(f"against {g:g}" for g in AGAINST) + " |",
                  "| --- | " + " | ".join("---" for _ in AGAINST) + " |"]
        for preset, by in s["evidence_by"].items():
            lines.append(f"| {preset} | " + " | ".join(
                f"{by[str(g)]['weighted_median']:.2f} ({by[str(g)]['raw_median']:.2f})"
                for g in AGAINST) + " |")
    a = s["agreement"]
    if a:
        lines += ["", f"The opponent took the loop law's best action at its true gamma in "
                      f"{a['law_best']:.1%} of the observations; a second search of its own "
                      f"game with another seed chose what it chose in {a['second_search']:.1%}."]
    text = "\n".join(lines) + "\n"
    (out / "report.md").write_text(text)
    print(text, file=sys.stderr)
    return text
