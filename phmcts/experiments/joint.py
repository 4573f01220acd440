"""``phmcts experiment joint``: the planner as an interaction-aware joint predictor.

For every pair, seed and heuristic, PH-MCTS plans the scene (30,000 iterations, gammas
``--gamma-ego``/``--gamma-opponent``, default 0.5) from that heuristic's prediction; the
opponent trajectory of the returned joint plan (*inferred*) and the heuristic's most
probable mode (*prediction*) are compared with the recorded opponent positions at the
planning steps (0.5 ... 2.5 s): ADE, FDE and the error at every step. The noisy-GT
prediction of (pair, seed) is drawn from ``Generator([seed, pair index])`` as in
``experiment search``; the learned prediction does not depend on the seed (the search
does). The paper's comparison (Fig. comparison) is of the inferred trajectory against
the noisy ground truth it started from.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from data.outputs import write_text
from data.plotting import new_axes, save

from ..wiring.vocabulary import budget
from ..wiring.pairs import scene_for, select_pairs
from .common import check_gamma, mean_ci, pair_settings

HELP = "inferred vs predicted opponent trajectories against the ground truth"
QUICK_HELP = "4 pairs, 2 seeds, 3,000 iterations"
DEFAULT_PAIRS = 20
TIMING_KEYS = ("wall_time_s",)
HEURISTICS = ("noisy-gt", "learned")


def add_args(p, positive_int) -> None:
    p.add_argument("--heuristics", default=",".join(HEURISTICS), help="comma list")
    p.add_argument("--iterations", type=budget, default=30000)
    p.add_argument("--gamma-ego", type=float, default=0.5)
    p.add_argument("--gamma-opponent", type=float, default=0.5)


def parse_heuristics(text: str) -> list[str]:
    from data.errors import DataError
    hs = [t.strip() for t in text.split(",") if t.strip()]
    if not hs or any(h not in HEURISTICS for h in hs):
        raise DataError(f"bad --heuristics {text!r}: choose from {', '.join(HEURISTICS)}")
    return hs


def build(args) -> tuple[dict, list[dict]]:
    hs = parse_heuristics(args.heuristics)
    gammas = [check_gamma(args.gamma_ego), check_gamma(args.gamma_opponent)]
    its = args.iterations
    if args.quick:
        args.pairs, args.seeds, its = min(args.pairs, 4), min(args.seeds, 2), min(its, 3000)
    pairs = select_pairs(args.data_root, args.scenario, args.split, args.pairs)
    settings = pair_settings(args, args.pairs, pairs) | {
        "heuristics": hs, "iterations": its, "gamma_ego": gammas[0],
        "gamma_opponent": gammas[1]}
    jobs = [{"pair": p, "pair_index": i, "seed": s, "heuristic": h, "iterations": its,
             "gammas": gammas, "data_root": args.data_root, "checkpoint": args.checkpoint}
            for i, p in enumerate(pairs) for s in range(args.seeds) for h in hs]
    return settings, jobs


def errors_job(job: dict, heuristic: str, noise_m: float | None = None) -> tuple:
    """Plans ``job`` with ``heuristic``; returns (plan result, the opponent errors)."""
    import torch

    from ..wiring import planning
    torch.set_num_threads(1)
    fd, scene = scene_for(job)
    obstacles = planning.traffic_obstacles(job.get("traffic", "none"), fd, scene,
                                           checkpoint=job.get("checkpoint"))
    return planning.plan_errors(
        fd, scene, heuristic, job["iterations"], job["seed"], job["pair_index"],
        gammas=tuple(job["gammas"]), checkpoint=job.get("checkpoint"),
        noise_m=planning.NOISE_M if noise_m is None else noise_m, obstacles=obstacles)


def run_job(job: dict) -> dict:
    res, err = errors_job(job, job["heuristic"])
    return {k: job[k] for k in ("pair_index", "seed", "heuristic")} | {
        f"{k}_by_step": [round(float(x), 4) for x in v] for k, v in err.items()} | {
        "wall_time_s": res.wall_time_s}


def error_summary(rows: list[dict]) -> dict:
    """ADE/FDE of ``inferred`` and ``prediction``, their paired ADE difference, the share
    of rows the inferred trajectory wins and the error at every step."""
    arr = {k: np.array([r[f"{k}_by_step"] for r in rows]) for k in ("inferred", "prediction")}
    out = {k: {"ADE": mean_ci(a.mean(1)), "FDE": mean_ci(a[:, -1]),
               "by_step": [mean_ci(c) for c in a.T]} for k, a in arr.items()}
    diff = arr["inferred"].mean(1) - arr["prediction"].mean(1)
    out["ade_difference"] = mean_ci(diff)
    out["inferred_better_share"] = mean_ci(diff < 0)
    out["rows"] = len(rows)
    return out


def aggregate(records: list[dict], settings: dict) -> dict:
    return {"by_heuristic": {h: error_summary([r for r in records if r["heuristic"] == h])
                             for h in settings["heuristics"]
                             if any(r["heuristic"] == h for r in records)}}


def plot_errors(by: dict, dt: float = 0.5, ax=None):
    ax = new_axes(ax, (7, 4.5))
    for k, (name, s) in enumerate(by.items()):
        color = f"C{k}"
        for what, ls in (("inferred", "-"), ("prediction", "--")):
            mu = np.array([c["mean"] for c in s[what]["by_step"]])
            ci = np.array([c["ci95"] for c in s[what]["by_step"]])
            t = dt * np.arange(1, len(mu) + 1)
            ax.plot(t, mu, ls, marker="o", color=color, label=f"{name}: {what}")
            ax.fill_between(t, mu - ci, mu + ci, color=color, alpha=0.12)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("opponent position error [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def error_rows(by: dict) -> list[str]:
    def ci(c):
        return f"{c['mean']:.3f} ± {c['ci95']:.3f}"
    lines = ["| heuristic | runs | inferred ADE | inferred FDE | prediction ADE | "
             "prediction FDE | ADE inferred - prediction | inferred better |",
             "| --- |" + " --- |" * 7]
    for name, s in by.items():
        lines.append(f"| {name} | {s['rows']} | {ci(s['inferred']['ADE'])} | "
                     f"{ci(s['inferred']['FDE'])} | {ci(s['prediction']['ADE'])} | "
                     f"{ci(s['prediction']['FDE'])} | {ci(s['ade_difference'])} | "
                     f"{100 * s['inferred_better_share']['mean']:.0f}% |")
    return lines


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"], doc["settings"]
    save(plot_errors(s["by_heuristic"]), out / "joint_errors.png")
    lines = ["# Joint-prediction experiment", "", f"Command: `{doc['command']}`", "",
             f"{st['n_pairs']} pairs of {st['scenario']} ({st['split']} files) x "
             f"{st['seeds']} seeds; PH-MCTS, {st['iterations']} iterations, gamma ego "
             f"{st['gamma_ego']}, opponent {st['gamma_opponent']}. Errors in metres against "
             "the recorded opponent over the 2.5 s horizon (mean ± 95% interval).", "",
             *error_rows(s["by_heuristic"]), "", "![errors by step](joint_errors.png)"]
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text
