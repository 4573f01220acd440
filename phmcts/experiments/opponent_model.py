"""``phmcts experiment opponent-model``: how well the inference's law predicts the opponent.

The loop's inference (:mod:`planner.inference.inference`) scores each observed opponent action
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
  - ``fitted-pooled``: ``T``, the pool width ``h`` and the lapse ``epsilon`` of
    :func:`planner.inference.inference.rank_law` by maximum likelihood (meant for ``--searches
    candidates``, where every candidate has its own search; the candidates mode's
    default law, :data:`planner.inference.inference.LAWS`, is this fit on the training files).

  ``--searches candidates`` runs the loop's inference with one search per candidate,
  unpruned, so that every candidate's ranks are recorded at every step and a replay
  under any law is exact.

* **Agreement**:
  - ``law best``: how often the opponent took the law's best action at its true gamma;
  - ``second search``: how often a second search of the opponent's own game (its true
    gamma, the ranges it planned with, another seed) chose the action it took. That is
    the ceiling for any rule that reads one search.

* **Evidence by 1.5 s** against 0, 0.2, 0.5, 0.8 and 1 (weighted ``kappa lambda`` and
  unweighted; ``identifiability``'s *realised* column is the ideal observer's on the
  same loops): from the loop's one search, and from one search of each of these
  gammas' own games per step (``searches="candidates"``, common random numbers), which
  tells how much of the gap is the one search's continuations (those of the estimate,
  not of the candidate). Both are read with the loop's law; the five gammas' own
  searches without its pooling (they are too far apart to pool).

* **Replays**: the posterior re-run on the recorded decisions under each law (``kappa``
  and ``lambda`` as in the loop), with the loop's belief criteria: within 0.1 of the
  truth from 1.5 s or earlier to the end, and the error at 1.5 s and at the end. A replay
  keeps the loop's searches, which were made at the loop's own estimate. So it is exact
  for the loop's law (tested) and an approximation for the others.

Learned heuristic only, like ``identifiability``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from data.outputs import write_text
from planner.game.config import BELIEF_BY_S, BELIEF_TOL

from ..wiring.vocabulary import PRESETS, add_law_args, add_searches_arg, budget, from_flags
from ..wiring.loops import add_contest_args, contested_pairs, loop_budget, run_loop
from .common import pair_settings
from .identifiability import GAMMAS, opponent_view
from .opponent_law import (FITS, Law, criteria, evidence, fit, nll, record_likelihood,
    replay, stack)

HELP = "how well the inference's law predicts the opponent; its rationality fitted by ML"
QUICK_HELP = "1 pair, 1 seed, 1 s loops of 2,000 iterations"
DEFAULT_PAIRS = 12
DEFAULT_SPLIT = "train"
TIMING_KEYS = ("wall_time_s",)
PRESETS_DEFAULT = "courteous-opponent,both-egoistic"
LAWS = ("loop", *FITS)
AGAINST = GAMMAS  # the gammas identifiability compares with


def add_args(p, positive_int) -> None:
    p.add_argument("--presets", default=PRESETS_DEFAULT, help="comma list of presets")
    p.add_argument("--duration", type=float, default=8.0, metavar="S", help="loop length")
    p.add_argument("--iterations", type=budget, default=30000, help="per plan")
    add_searches_arg(p)  # one per candidate: recorded unpruned, every law's replay exact
    add_law_args(p)  # the law the loop runs with
    add_contest_args(p)


def build(args) -> tuple[dict, list[dict]]:
    presets, duration, its = loop_budget(args, 1, 1.0)
    law = _law_switches(args)  # bad switches found before any data is read
    pairs = contested_pairs(args)
    settings = pair_settings(args, args.pairs, pairs) | {
        "presets": presets, "duration_s": duration, "iterations": its,
        "max_gap_s": args.max_gap, "inference": law}
    jobs = [{"pair": p, "pair_index": i, "seed": s, "preset": name, "data_root":
             args.data_root, "checkpoint": args.checkpoint, "duration_s": duration,
             "iterations": its, "inference": settings["inference"]}
            for i, p in enumerate(pairs) for s in range(args.seeds) for name in presets]
    return settings, jobs


def run_job(job: dict) -> dict:
    import time

    from planner.loop.closed_loop import SimConfig
    from planner.inference.inference import GammaEstimator, shown_accelerations
    from planner.loop.loop_traffic import TrafficSeen
    t0 = time.perf_counter()
    sim = SimConfig(duration_s=job["duration_s"], iterations=job["iterations"],
                    inference=_inference(job["inference"]))
    est = GammaEstimator(sim.inference)
    rows = {"ranks": [], "lambda": [], "actions": []}
    speeds = []

    def observer(k, decision, v_then, v_now, action):
        values, se, lam = decision
        rows["ranks"].append(_ranks(values, se))
        rows["lambda"].append(round(float(lam), 6))
        rows["actions"].append(int(action))
        speeds.append((v_then, v_now))

    run = run_loop(job, sim, "learned", observer)
    res, agents, h, traffic, cfg = run.res, run.agents, run.heuristic, run.traffic, run.cfg
    span = sim.inference.window * sim.sim_dt
    rows["match"] = [np.round(est.match(shown_accelerations(v0, span, agents[1].vmax,
                                                            cfg.actions),
                                        (v1 - v0) / span), 8).tolist() for v0, v1 in speeds]
    more = _more_searches(res, h, agents, TrafficSeen(traffic), len(rows["actions"]),
                          job["iterations"], round(BELIEF_BY_S / sim.sim_dt))
    return {k: job[k] for k in ("pair_index", "seed", "preset")} | {
        "gamma_opponent": PRESETS[job["preset"]][1], "gammas": est.gammas.tolist(),
        "sim_dt": sim.sim_dt, "loop_estimate": [round(float(x), 6) for x in res.gamma_estimate],
        **rows, **more, "wall_time_s": time.perf_counter() - t0}


LAW_SWITCHES = ("searches", "temperature", "pool_width", "lapse")


def _law_switches(args) -> dict:
    """The loop's inference settings (its mode and law, the mode's defaults filled in)."""
    from planner.inference.inference import LAWS, RankLaw
    d = LAWS[args.searches]
    law = from_flags(RankLaw, *(getattr(d, k) if getattr(args, k) is None
                                else getattr(args, k) for k in LAW_SWITCHES[1:]))
    return {"searches": args.searches} | {k: getattr(law, k) for k in LAW_SWITCHES[1:]}


def _inference(switches: dict):
    """The loop's inference; with one search per candidate, no pruning (every
    candidate's ranks are recorded, so a replay under any law is exact)."""
    from planner.inference.inference import InferenceConfig, RankLaw
    prune = {"prune": 0.0} if switches["searches"] == "candidates" else {}
    rank = RankLaw(*(switches[k] for k in LAW_SWITCHES[1:]))
    return InferenceConfig(searches=switches["searches"], rank=rank, **prune)


def loop_law(settings: dict) -> Law:
    """The law the loop ran with (runs from before the switches: the estimate mode's)."""
    from planner.inference.inference import LAWS
    inf = settings.get("inference", {})
    d = LAWS[inf.get("searches", "estimate")]
    t, h, e = (inf.get(k, getattr(d, k)) for k in LAW_SWITCHES[1:])
    return Law(t, 0.0, h, e)


def _more_searches(res, heuristic, agents, seen, steps: int, iterations: int,
                   own_steps: int) -> dict:
    """After the loop, from its states: at every step a second search of the opponent's
    own game (its true gamma, another seed; ``second_search``: the first action it
    chose), and at the first ``own_steps`` steps one search of each :data:`AGAINST`
    gamma's own game (``own_ranks [k, 5, A]``, ``own_lambda [k]``)."""
    from planner.game.config import PlannerConfig
    from planner.inference.inference import GammaEstimator, InferenceConfig
    from planner.inference.sources import CandidateSearches, OpponentGame
    from planner.search.plan import plan
    cfg = PlannerConfig()
    own = GammaEstimator(InferenceConfig(candidates=AGAINST, searches="candidates"))
    searches = CandidateSearches(iterations)
    out = {"second_search": [], "own_ranks": [], "own_lambda": []}
    for k in range(steps):
        e, o, ranges = opponent_view(res, heuristic, agents, cfg, k)
        tr = {"obstacles": seen.at(k), "t_root": float(res.t[k])}
        first = plan([e, o], cfg, "ph-mcts", ranges, "heuristic", iterations,
                     9_000_011 + 1000 * k, **tr).opponent_actions[0]
        out["second_search"].append(int(cfg.actions.index(first)))
        if k < own_steps:
            values, se, lam = searches.decide(OpponentGame(
                e, o, cfg, ranges, tr["obstacles"], tr["t_root"], 9_500_017 + k), own)
            out["own_ranks"].append(_ranks(values, se))
            out["own_lambda"].append(round(float(lam), 6))
    return out


def _ranks(values: np.ndarray, se: np.ndarray) -> list:
    """The expected ranks ``[M, A]`` of one decision as JSON (None: unavailable)."""
    from planner.inference.inference import expected_ranks
    return [[round(float(x), 6) if np.isfinite(x) else None for x in row]
            for row in expected_ranks(values, se)]


def _records(records: list[dict]) -> list[dict]:
    """The records with their ranks as floats (None back to NaN)."""
    def floats(obs):
        return [[[np.nan if x is None else x for x in row] for row in o] for o in obs]
    return [r | {"ranks": floats(r["ranks"]), "own_ranks": floats(r.get("own_ranks", []))}
            for r in records if r["actions"]]


def _by_preset(recs: list[dict], presets: list[str]):
    """``(preset, its records, the observations before BELIEF_BY_S)`` of each preset run."""
    for preset in presets:
        mine = [r for r in recs if r["preset"] == preset]
        if mine:
            yield preset, mine, int(round(BELIEF_BY_S / mine[0]["sim_dt"]))


def _evidence_summary(recs: list[dict], presets: list[str], law: Law) -> dict:
    out = {}
    unpooled = law._replace(pool_width=0.0)  # the AGAINST gammas are too far apart to pool
    for preset, mine, n in _by_preset(recs, presets):
        rows = [evidence(r["ranks"][:n], r["match"][:n], r["lambda"][:n], r["gammas"],
                         r["gamma_opponent"], AGAINST, law) for r in mine]
        own = [evidence(r["own_ranks"], r["match"][:len(r["own_ranks"])], r["own_lambda"],
                        AGAINST, r["gamma_opponent"], AGAINST, unpooled)
               for r in mine if r["own_ranks"]]
        out[preset] = {"loop_search": _medians(rows),
                       "per_candidate": _medians(own) if own else None}
        truth = mine[0]["gamma_opponent"]
        out[preset]["within_by"] = {
            "runs": len(mine),
            "loop": sum(abs(r["loop_estimate"][min(n, len(r["loop_estimate"]) - 1)] - truth)
                        <= BELIEF_TOL + 1e-9 for r in mine),
            "per_candidate": sum(abs(posterior_mean(x) - truth) <= BELIEF_TOL + 1e-9 for x in own)}
    return out


def _medians(rows: list[dict]) -> dict:
    """``{gamma: {"weighted_median", "raw_median"}}`` over loops of :func:`evidence`."""
    return {str(g): {"weighted_median": float(np.median([x[g][0] for x in rows])),
                     "raw_median": float(np.median([x[g][1] for x in rows]))}
            for g in AGAINST}


def posterior_mean(llr: dict) -> float:
    """The posterior mean over the gammas of ``llr`` (``{gamma: (weighted, raw)}`` for
    the truth against each, :func:`opponent_law.evidence`) from a uniform prior, the
    weighted evidence counted: ``w_g ∝ exp(-llr_g)``."""
    g = np.array(list(llr))
    log_w = -np.array([v[0] for v in llr.values()])
    w = np.exp(log_w - log_w.max())
    return float(g @ w / w.sum())


def aggregate(records: list[dict], settings: dict) -> dict:
    recs = _records(records)
    if not recs:
        return {"observations": 0, "laws": {}, "agreement": {}}
    ranks, _, _, truth, _ = stack(recs)
    acts = np.concatenate([r["actions"] for r in recs])
    best = np.nanargmin(np.where(np.isfinite(ranks[np.arange(len(truth)), truth]),
                                 ranks[np.arange(len(truth)), truth], np.inf), axis=1)
    again = np.concatenate([r["second_search"] for r in recs])
    params = {"loop": loop_law(settings)} | {name: fit(recs, free)
                                             for name, free in FITS.items()}
    laws = {}
    for name, law in params.items():
        by = {}
        for preset in settings["presets"]:
            rows = [criteria(r, replay(r, law)) for r in recs if r["preset"] == preset]
            if rows:
                by[preset] = {"runs": len(rows), "staying": sum(x["staying"] for x in rows),
                              "error_by_mean": float(np.mean([x["error_by"] for x in rows])),
                              "error_end_mean": float(np.mean([x["error_end"] for x in rows]))}
        laws[name] = law._asdict() | {"nll": nll(recs, law), "replay": by,
                                      "best_gamma": _best_gamma(recs, law, settings["presets"])}
    return {"observations": int(len(acts)), "laws": laws,
            "evidence_by": _evidence_summary(recs, settings["presets"], params["loop"]),
            "agreement": {"law_best": float(np.mean(best == acts)),
                          "second_search": float(np.mean(again == acts))}}


def _best_gamma(recs: list[dict], law: Law, presets: list[str]) -> dict:
    """``{preset: {"before": gamma, "after": gamma}}``: the candidate whose law explains
    the preset's observations best, all its loops pooled (unweighted log likelihood),
    before ``BELIEF_BY_S`` and from then on (a law that finds the opponent likelier at another
    gamma than its own is biased there)."""
    out = {}
    for preset, mine, n in _by_preset(recs, presets):
        total = np.zeros((2, len(mine[0]["gammas"])))
        for r in mine:
            log = np.log(np.maximum(record_likelihood(r, law), 1e-300))
            total += [log[:n].sum(0), log[n:].sum(0)]
        g = np.asarray(mine[0]["gammas"])
        out[preset] = {"before": float(g[np.argmax(total[0])]),
                       "after": float(g[np.argmax(total[1])])}
    return out


def _best_gamma_lines(s: dict, st: dict) -> list[str]:
    """The table of the gamma whose law explains the opponent best (if computed)."""
    if not any("best_gamma" in law for law in s["laws"].values()):
        return []
    lines = ["", f"The gamma whose law explains the opponent best, all loops of a preset "
                  f"pooled, before {BELIEF_BY_S} s / from then on (truth: "
                  + ", ".join(f"{p} {PRESETS[p][1]:g}" for p in st["presets"]) + "):", "",
              "| law | " + " | ".join(st["presets"]) + " |",
              "| --- | " + " | ".join("---" for _ in st["presets"]) + " |"]
    for name in [n for n in LAWS if "best_gamma" in s["laws"].get(n, {})]:
        b = s["laws"][name]["best_gamma"]
        lines.append(f"| {name} | " + " | ".join(
            f"{b[p]['before']:g} / {b[p]['after']:g}" if p in b else ""
            for p in st["presets"]) + " |")
    return lines


def _evidence_lines(s: dict) -> list[str]:
    """The evidence by BELIEF_BY_S and the estimates within BELIEF_TOL then (if
    computed)."""
    if not s.get("evidence_by"):
        return []
    lines = ["", f"The evidence by {BELIEF_BY_S} s: the log likelihood ratio [nats] for the "
                  "truth against each gamma, median over loops, weighted kappa lambda as "
                  "the loop weighs it (unweighted in brackets), from the loop's one search "
                  "and from one search of each candidate's own game (`experiment "
                  "identifiability`'s *realised* column is the ideal observer's):", "",
              "| preset | evidence from | " + " | ".join(
                  f"against {g:g}" for g in AGAINST) + " |",
              "| --- | --- | " + " | ".join("---" for _ in AGAINST) + " |"]
    for preset, by in s["evidence_by"].items():
        for what, key in (("the loop's search", "loop_search"),
                          ("per-candidate searches", "per_candidate")):
            if by[key] is not None:
                lines.append(f"| {preset} | {what} | " + " | ".join(
                    f"{by[key][str(g)]['weighted_median']:.2f} "
                    f"({by[key][str(g)]['raw_median']:.2f})" for g in AGAINST) + " |")
    lines += ["", f"Within {BELIEF_TOL} of the truth at {BELIEF_BY_S} s: the loop's estimate, "
                  "and the posterior mean over the gammas above (uniform prior) from the "
                  "per-candidate searches' weighted evidence:", "",
              "| preset | the loop | per-candidate searches |", "| --- | --- | --- |"]
    for preset, by in s["evidence_by"].items():
        w = by["within_by"]
        lines.append(f"| {preset} | {w['loop']}/{w['runs']} | "
                     f"{w['per_candidate']}/{w['runs']} |")
    return lines


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"], doc["settings"]
    lines = ["# How well the inference's law predicts the opponent", "",
             f"Command: `{doc['command']}`", "",
             f"{st['n_pairs']} contested pairs of {st['scenario']} ({st['split']} files) x "
             f"{st['seeds']} seeds, {st['duration_s']} s loops of {st['iterations']} "
             f"iterations per plan; {s['observations']} observations.", "",
             f"The loop's inference: `{st.get('inference', {}).get('searches', 'estimate')}` "
             "(one search at the estimate, or one per candidate), its law as in the first "
             "row.", "",
             "| law | T | inertia | pool width | lapse | nats per observation at the truth | "
             + " | ".join(
                 f"{p}: staying within {BELIEF_TOL} from <= {BELIEF_BY_S} s | "
                 f"{p}: error at {BELIEF_BY_S} s / end"
                 for p in st["presets"]) + " |",
             "| --- | --- | --- | --- | --- | --- | " + " | ".join(
                 "--- | ---" for _ in st["presets"]) + " |"]
    for name in [n for n in LAWS if n in s["laws"]]:
        law, cells = s["laws"][name], []
        for p in st["presets"]:
            r = law["replay"].get(p)
            cells += ["" , ""] if r is None else [
                f"{r['staying']}/{r['runs']}",
                f"{r['error_by_mean']:.3f} / {r['error_end_mean']:.3f}"]
        lines.append(f"| {name} | {law['temperature']:.3f} | {law['inertia']:.3f} | "
                     f"{law['pool_width']:.3f} | {law['lapse']:.4f} | "
                     f"{law['nll']:.4f} | " + " | ".join(cells) + " |")
    lines += _best_gamma_lines(s, st) + _evidence_lines(s)
    a = s["agreement"]
    if a:
        lines += ["", f"The opponent took the loop law's best action at its true gamma in "
                      f"{a['law_best']:.1%} of the observations; a second search of its own "
                      f"game with another seed chose what it chose in {a['second_search']:.1%}."]
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text
