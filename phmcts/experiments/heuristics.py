"""``phmcts experiment heuristics``: the learned heuristic against noisy ground truth.

PH-MCTS with the learned predictor and with the noisy-GT heuristic at 0.2 / 0.4 / 0.8 m
noise (variants ``learned``, ``noisy-gt@0.2`` ...), for every pair, seed and iteration
budget: the ego reward of the returned plan versus iterations, at the largest budget
the search depth and visits per layer, and the joint-prediction error (inferred and
predicted opponent trajectories against the recorded one, as in ``experiment joint``).
The noisy-GT draws of (pair, seed) come from ``Generator([seed, pair index])`` for every
noise level, so the levels differ only in scale (common random numbers).
"""

from __future__ import annotations

import re
from pathlib import Path

from data.errors import DataError
from data.outputs import write_text
from data.plotting import save

from ..wiring.pairs import select_pairs
from .common import pair_settings, parse_iterations
from .joint import error_rows, error_summary, errors_job, plot_errors
from .search import DEFAULT_ITERATIONS, QUICK_ITERATIONS, plot_rewards, reward_table
from .search_stats import summarise, wall_ms

HELP = "learned vs noisy-GT heuristics (0.2/0.4/0.8 m): reward, depth, joint error"
QUICK_HELP = "4 pairs, 2 seeds, 3 budgets"
DEFAULT_PAIRS = 20
TIMING_KEYS = ("wall_time_s",)
DEFAULT_VARIANTS = ("learned", "noisy-gt@0.2", "noisy-gt@0.4", "noisy-gt@0.8")


def add_args(p, positive_int) -> None:
    p.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                   help="comma list of learned and noisy-gt@NOISE_M")
    p.add_argument("--iterations", default=",".join(map(str, DEFAULT_ITERATIONS)))


def parse_variant(spec: str) -> tuple[str, float | None]:
    if spec == "learned":
        return "learned", None
    m = re.fullmatch(r"noisy-gt@(\d+(?:\.\d+)?)", spec)
    if not m or not 0 < float(m.group(1)) <= 5:
        raise DataError(f"bad variant {spec!r}: expected learned or noisy-gt@NOISE_M "
                        "(0 < NOISE_M <= 5)")
    return "noisy-gt", float(m.group(1))


def build(args) -> tuple[dict, list[dict]]:
    variants = [t.strip() for t in args.variants.split(",") if t.strip()]
    if not variants:
        raise DataError("--variants is empty")
    for v in variants:
        parse_variant(v)
    its = parse_iterations(args.iterations)
    if args.quick:
        args.pairs, args.seeds, its = min(args.pairs, 4), min(args.seeds, 2), \
            list(QUICK_ITERATIONS)
    pairs = select_pairs(args.data_root, args.scenario, args.split, args.pairs)
    settings = pair_settings(args, args.pairs, pairs) | {
        "methods": variants, "iterations": its, "gamma_ego": 0.5, "gamma_opponent": 0.5}
    jobs = [{"pair": p, "pair_index": i, "seed": s, "method": v, "iterations": n,
             "gammas": [0.5, 0.5], "data_root": args.data_root, "checkpoint": args.checkpoint}
            for i, p in enumerate(pairs) for s in range(args.seeds) for v in variants
            for n in its]
    return settings, jobs


def run_job(job: dict) -> dict:
    heuristic, noise = parse_variant(job["method"])
    res, err = errors_job(job, heuristic, noise)
    return {k: job[k] for k in ("pair_index", "seed", "method", "iterations")} | {
        "ego_reward": res.ego_reward, "safe": res.safe, "max_depth": res.max_depth,
        "visits_by_layer": res.visits_by_layer, "wall_time_s": res.wall_time_s} | {
        f"{k}_by_step": [round(float(x), 4) for x in v] for k, v in err.items()}


def aggregate(records: list[dict], settings: dict) -> dict:
    s = summarise(records, settings["methods"], settings["iterations"])
    top = s["max_iterations"]
    s["joint_at_max_iterations"] = {
        v: error_summary([r for r in records if r["method"] == v and r["iterations"] == top])
        for v in settings["methods"]
        if any(r["method"] == v and r["iterations"] == top for r in records)}
    return s


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"], doc["settings"]
    its = st["iterations"]
    save(plot_rewards(s, its), out / "rewards.png")
    save(plot_errors(s["joint_at_max_iterations"]), out / "joint_errors.png")
    lines = ["# Heuristics experiment", "", f"Command: `{doc['command']}`", "",
             f"{st['n_pairs']} pairs of {st['scenario']} ({st['split']} files) x "
             f"{st['seeds']} seeds; PH-MCTS, gammas 0.5.", "",
             *reward_table(s, its, "heuristic"), "", "![rewards](rewards.png)", "",
             f"## At {s['max_iterations']} iterations", "",
             "| heuristic | max depth | layer-2 V_Max / V_Other | ms / plan |",
             "| --- | --- | --- | --- |"]
    for m, t in s["at_max_iterations"].items():
        ms = wall_ms(doc["records"], timings, m, s["max_iterations"])["mean"]
        lines.append(f"| {m} | {t['max_depth']['mean']:.2f} ± {t['max_depth']['ci95']:.2f} | "
                     f"{t['v_max'][1]:.0f} / {t['v_other'][1]:.0f} | "
                     f"{'–' if ms is None else f'{ms:.1f}'} |")
    lines += ["", "Joint prediction (metres against the recorded opponent over 2.5 s):", "",
              *error_rows(s["joint_at_max_iterations"]), "",
              "![joint errors](joint_errors.png)"]
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text
