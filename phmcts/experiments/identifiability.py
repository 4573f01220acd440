"""``phmcts experiment identifiability``: how much the opponent's actions could tell.

What any inference rule could learn of the opponent's gamma in a loop, whatever the
rule. Each job (a contested pair from its contested start, a preset, a seed) runs the
closed loop of ``closed-loop`` for ``--until`` seconds. At every step ``k`` the
opponent's *own* planner (its game from the loop's state, the learned prediction of the
ego it planned with) is run again for every gamma of ``--gammas`` (the truth added)
with ``--draws`` seeds of its own: the empirical law ``P_gamma,k`` of its first action.
An *ideal observer*, who knew these laws exactly (the loop's inference knows them only
through one search), expects to gain

    I(gamma) = sum_k KL(P_truth,k || P_gamma,k)                           [nats]

of log likelihood ratio for the truth against ``gamma`` by ``--until``, and gains on
the actions the opponent actually took (its own, independent draws)

    L(gamma) = sum_k log P_truth,k(a_k) / P_gamma,k(a_k).

Its *belief*: the posterior mean of gamma over ``--gammas`` (the truth added) from a
uniform prior, updated with these laws on the actions taken, after each step,

    gamma_hat_k = sum_g g w_k(g),  w_k(g) proportional to prod_{k' < k} P_g,k'(a_k'),

and the first time from which it stays within the loops' belief tolerance
(``planner.game.config.BELIEF_TOL``) of the truth to the end of ``--until``: what the
closed loop's criterion (within that from ``BELIEF_BY_S`` on) reads for this observer.

Laws are smoothed by half a draw per action (so that a law from a few draws gives no
action probability 0; with few draws this inflates ``I`` a little, so small values are
the robust reading). With equal priors on the two, ``L = 3`` nats puts 95% on the
truth. Small ``I`` for a ``gamma`` means the truth and it *act alike* in these states:
no rule can tell them apart from these observations, and a posterior mean can only
land between them. The learned heuristic only (the opponent's view is then the
prediction the loop recomputes; noisy GT would need the opponent's noise draws).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from data.constants import FRAME_DT
from data.errors import DataError
from data.outputs import write_text
from data.plotting import new_axes, save
from planner.game.config import BELIEF_BY_S, BELIEF_TOL

from ..wiring.vocabulary import PRESETS, budget
from ..wiring.loops import add_contest_args, contested_pairs, parse_presets, run_loop
from .common import pair_settings

HELP = "what the opponent's actions could tell of its gamma (ideal observer, per loop)"
QUICK_HELP = "1 pair, 1 seed, 0.3 s, 3 draws of 1,000 iterations"
DEFAULT_PAIRS = 8
TIMING_KEYS = ("wall_time_s",)
PRESETS_DEFAULT = "courteous-opponent,both-egoistic"
SURE_NATS = 3.0  # L at which equal priors give the truth 95%
GAMMAS = (0.0, 0.2, 0.5, 0.8, 1.0)  # compared with the truth by default


def add_args(p, positive_int) -> None:
    p.add_argument("--presets", default=PRESETS_DEFAULT, help="comma list of presets")
    p.add_argument("--gammas", default=",".join(f"{g:g}" for g in GAMMAS),
                   help="comma list of gammas to compare with the truth (added)")
    p.add_argument("--draws", type=positive_int, default=12, help="seeds per gamma and step")
    p.add_argument("--until", type=float, default=1.5, metavar="S",
                   help="seconds of loop observed (default 1.5)")
    p.add_argument("--iterations", type=budget, default=30000, help="per plan")
    add_contest_args(p)


def parse_gammas(text: str) -> list[float]:
    try:
        g = sorted({round(float(t), 4) for t in text.split(",") if t.strip()})
    except ValueError:
        g = []
    if not g or not all(0 <= x <= 1 for x in g):  # (NaN fails the test too)
        raise DataError(f"bad --gammas {text!r}: a comma list of values in [0, 1]")
    return g


def build(args) -> tuple[dict, list[dict]]:
    presets = parse_presets(args.presets)
    gammas = parse_gammas(args.gammas)
    if not 0 < args.until <= 8:
        raise DataError("--until must be in (0, 8] s")
    until, draws, its = args.until, args.draws, args.iterations
    if args.quick:
        args.pairs, args.seeds, until, draws, its = 1, 1, min(until, 0.3), min(draws, 3), \
            min(its, 1000)
    pairs = contested_pairs(args)
    settings = pair_settings(args, args.pairs, pairs) | {
        "presets": presets, "gammas": gammas, "draws": draws, "until_s": until,
        "iterations": its, "max_gap_s": args.max_gap}
    jobs = [{"pair": p, "pair_index": i, "seed": s, "preset": name, "data_root":
             args.data_root, "checkpoint": args.checkpoint, "gammas": gammas,
             "draws": draws, "until_s": until, "iterations": its}
            for i, p in enumerate(pairs) for s in range(args.seeds) for name in presets]
    return settings, jobs


def information(counts: np.ndarray, truth: int, observed: np.ndarray):
    """``(I [G], L [G])`` from the draws' action counts ``[K, G, A]`` (steps, gammas,
    actions), the truth's index among the gammas and the observed action indices
    ``[K]``: the expected and the realised log likelihood ratio of the truth against each
    gamma, summed over the steps (see the module docstring; half a draw of smoothing)."""
    c = np.asarray(counts, dtype=float) + 0.5
    law = c / c.sum(2, keepdims=True)
    pt = law[:, truth][:, None, :]
    kl = (pt * np.log(pt / law)).sum(2).sum(0)
    k = np.arange(law.shape[0])
    obs = law[k, :, np.asarray(observed)]  # [K, G]
    llr = (np.log(obs[:, truth][:, None]) - np.log(obs)).sum(0)
    return kl, llr


def ideal_belief(counts: np.ndarray, gammas, observed: np.ndarray,
                 grid=None) -> np.ndarray:
    """``[K + 1]``: the ideal observer's posterior mean of gamma before each of the ``K``
    steps and after the last (see the module docstring), from the draws' action counts
    ``[K, G, A]``, the ``G`` gammas and the observed action indices ``[K]`` (uniform prior,
    the laws smoothed by half a draw as in :func:`information`). With ``grid`` the
    candidates are those gammas instead, each one's law interpolated linearly in gamma
    between the measured ones (a sensitivity check of the grid, not a measured law)."""
    c = np.asarray(counts, dtype=float) + 0.5
    law = c / c.sum(2, keepdims=True)
    g = np.asarray(gammas, dtype=float)
    if grid is not None:  # linear in gamma between the bracketing measured laws
        grid = np.asarray(grid, dtype=float)
        lo = np.clip(np.searchsorted(g, grid, side="right") - 1, 0, len(g) - 2)
        w = np.clip((grid - g[lo]) / (g[lo + 1] - g[lo]), 0.0, 1.0)[None, :, None]
        law = law[:, lo] * (1 - w) + law[:, lo + 1] * w
        law, g = law / law.sum(2, keepdims=True), grid
    k = np.arange(law.shape[0])
    log_l = np.vstack([np.zeros(law.shape[1]),
                       np.cumsum(np.log(law[k, :, np.asarray(observed)]), 0)])  # [K+1, G]
    w = np.exp(log_l - log_l.max(1, keepdims=True))
    return (w / w.sum(1, keepdims=True)) @ g


def held_from(belief: np.ndarray, truth: float, dt: float) -> float | None:
    """The first time [s] from which ``belief [K + 1]`` (at ``0, dt, ..``) stays within
    ``BELIEF_TOL`` of ``truth`` to its end (None if it ends outside)."""
    from planner.loop.sim_record import converged_at
    return converged_at(dt * np.arange(len(belief)), np.asarray(belief), truth)


def opponent_view(res, heuristic, agents, cfg, k: int):
    """``(ego, opponent, ranges)``: the two agents at step ``k`` of the loop result
    ``res`` and the confidence ranges on the ego that the opponent's own planner had
    there (the learned prediction, recomputed from the loop's record)."""
    from planner.game.ranges import ranges_from_prediction
    from planner.loop.sim_record import owed_at
    e, o = (replace(a, s0=float(res.s[k, i]), v0=float(res.v[k, i]),
                    stop_s=owed_at(a.stop_s, res.s[:k + 1, i], res.v[:k + 1, i]))
            for i, a in enumerate(agents))
    return e, o, ranges_from_prediction(heuristic.predict(0, res.record_until(k)), e, cfg,
                                        agent=0)


def run_job(job: dict) -> dict:
    import time

    from planner.loop.closed_loop import SimConfig
    from planner.search.plan import plan
    t0 = time.perf_counter()
    go = PRESETS[job["preset"]][1]
    from planner.loop.loop_traffic import TrafficSeen
    sim = SimConfig(duration_s=job["until_s"], iterations=job["iterations"])
    run = run_loop(job, sim, "learned")
    res, agents, h, traffic, cfg = run.res, run.agents, run.heuristic, run.traffic, run.cfg
    seen = TrafficSeen(traffic)
    gammas = sorted(set(job["gammas"]) | {go})
    steps = len(res.t) - 1
    counts = np.zeros((steps, len(gammas), cfg.n_actions), np.int64)
    for k in range(steps):
        obstacles = seen.at(k)  # (once a step: a predicted view refreshes on the call)
        e, o_k, ranges = opponent_view(res, h, agents, cfg, k)
        for i, g in enumerate(gammas):
            o = replace(o_k, gamma=g)
            for d in range(job["draws"]):
                first = plan([e, o], cfg, "ph-mcts", ranges, "heuristic", job["iterations"],
                             7_000_003 + 1000 * k + d, obstacles=obstacles,
                             t_root=float(res.t[k])).opponent_actions[0]
                counts[k, i, cfg.actions.index(first)] += 1
    observed = [cfg.actions.index(a) for a in res.a[:steps, 1]]
    kl, llr = information(counts, gammas.index(go), np.asarray(observed))
    return {k: job[k] for k in ("pair_index", "seed", "preset")} | {
        "gamma_opponent": go, "gammas": gammas, "steps": steps, "sim_dt": sim.sim_dt,
        "counts": counts.tolist(), "observed": observed,
        "expected_nats": [round(float(x), 4) for x in kl],
        "realised_nats": [round(float(x), 4) for x in llr],
        "wall_time_s": time.perf_counter() - t0}


def aggregate(records: list[dict], settings: dict) -> dict:
    out = {}
    for name in settings["presets"]:
        rows = [r for r in records if r["preset"] == name]
        if not rows:
            continue
        gammas, truth = rows[0]["gammas"], rows[0]["gamma_opponent"]
        per = {}
        for i, g in enumerate(gammas):
            if g == truth:
                continue
            e = np.array([r["expected_nats"][i] for r in rows])
            rl = np.array([r["realised_nats"][i] for r in rows])
            per[str(g)] = {"expected_median": float(np.median(e)), "expected_min": float(e.min()),
                           "expected_max": float(e.max()),
                           "realised_median": float(np.median(rl)),
                           "sure": int((rl >= SURE_NATS).sum())}
        held, fine = ([held_from(ideal_belief(r["counts"], gammas, r["observed"], grid),
                                 truth, r.get("sim_dt", FRAME_DT)) for r in rows]
                      for grid in (None, _loop_candidates()))
        out[name] = {"runs": len(rows), "truth": truth, "against": per,
                     "ideal_held_by_1_5_s": _held_by(held),
                     "ideal_held_from_s": [None if h is None else round(h, 3) for h in held],
                     "ideal_held_by_1_5_s_interpolated": _held_by(fine)}
    return {"by_preset": out}


def _loop_candidates() -> tuple[float, ...]:
    """The closed loop's candidate gammas (``InferenceConfig.candidates``)."""
    from planner.inference.inference import InferenceConfig
    return InferenceConfig.candidates


def _held_by(held: list) -> int:
    return sum(h is not None and h <= BELIEF_BY_S + 1e-9 for h in held)


def plot_information(summary: dict, records: list[dict], ax=None):
    """Expected nats ``I`` against each gamma, one dot per loop, per preset."""
    ax = new_axes(ax, (7, 4.5))
    for m, (name, s) in enumerate(summary["by_preset"].items()):
        rows = [r for r in records if r["preset"] == name]
        for r in rows:
            g = [x for x in r["gammas"] if x != s["truth"]]
            e = [v for x, v in zip(r["gammas"], r["expected_nats"]) if x != s["truth"]]
            ax.scatter(np.array(g) + 0.01 * (m - 0.5), e, s=12, alpha=0.6, color=f"C{m}")
        line = sorted([(float(x), v["expected_median"]) for x, v in s["against"].items()]
                      + [(s["truth"], 0.0)])  # the truth against itself: 0
        ax.plot(*zip(*line), "-", color=f"C{m}", label=f"{name} (truth {s['truth']}): median")
        ax.plot([s["truth"]], [0.0], "*", ms=12, color=f"C{m}")
    ax.axhline(SURE_NATS, color="black", ls="--", lw=1, label=f"{SURE_NATS:g} nats (95%)")
    ax.set_xlabel("gamma compared with the truth")
    ax.set_ylabel("expected log likelihood ratio [nats]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"], doc["settings"]
    save(plot_information(s, doc["records"]), out / "information.png")
    lines = ["# Identifiability of the opponent's gamma", "", f"Command: `{doc['command']}`",
             "", f"{st['n_pairs']} contested pairs of {st['scenario']} ({st['split']} files)"
             f" x {st['seeds']} seeds; the first {st['until_s']} s of each loop; "
             f"{st['draws']} draws of the opponent's planner ({st['iterations']} iterations)"
             " per gamma and step. *Expected*: I, the log likelihood ratio for the truth an "
             "ideal observer expects by then; *realised*: L, on the actions taken; *sure*: "
             f"loops with L >= {SURE_NATS:g} nats (95% for the truth at equal priors).", "",
             "| preset (truth) | against gamma | expected median [min, max] | "
             "realised median | sure |", "| --- | --- | --- | --- | --- |"]
    for name, p in s["by_preset"].items():
        for g, v in p["against"].items():
            lines.append(f"| {name} ({p['truth']}) | {g} | {v['expected_median']:.2f} "
                         f"[{v['expected_min']:.2f}, {v['expected_max']:.2f}] | "
                         f"{v['realised_median']:.2f} | {v['sure']}/{p['runs']} |")
    lines += ["", "The ideal observer's belief (posterior mean over these gammas from a "
              f"uniform prior, updated with their laws on the actions taken) within "
              f"{BELIEF_TOL:g} of the truth from {BELIEF_BY_S:g} s to the end of the "
              f"{st['until_s']} s:", ""]
    for name, p in s["by_preset"].items():
        held = ", ".join("-" if h is None else f"{h:.1f}" for h in p["ideal_held_from_s"])
        lines.append(f"- {name} ({p['truth']}): {p['ideal_held_by_1_5_s']}/{p['runs']} "
                     f"(held from [s]: {held}); on the loop's {len(_loop_candidates())} "
                     "candidates, their laws interpolated linearly between these: "
                     f"{p['ideal_held_by_1_5_s_interpolated']}/{p['runs']}")
    lines += ["", "![information](information.png)"]
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text
