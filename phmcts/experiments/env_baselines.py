"""``phmcts experiment env-baselines``: the environment's baselines on the same episodes
(issue 46).

Every contested pair (:func:`phmcts.wiring.loops.contested_pairs`) is an episode of
:class:`phmcts.env.InteractionEnv` for each policy of the controlled car
(:data:`phmcts.env.policies.POLICIES`: constant speed, IDM, MCTS, PH-MCTS) against each
driver of the other car (:data:`planner.game.config.DRIVERS`: PH-MCTS at
``--gamma-opponent``, IDM, the recorded human), the controlled car the pair's leader, its
gamma ``--gamma-ego``, the recorded traffic replayed unless ``--traffic none`` (then
``--traffic`` is what a PH-MCTS driver or policy sees of it). The episode's loop seed is
the experiments' ``seed * 10007 + pair index``, the same for every policy and driver, so
the comparisons are paired. Each record is the episode's outcome
(:func:`planner.loop.outcomes.pair_outcome`); the summary gives per driver and policy
each metric's ``{mean, ci95, median, n}`` over pairs, ``cleared`` the share of episodes
whose controlled car cleared the conflict.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from data.errors import DataError
from data.outputs import write_text
from data.plotting import save

from .common import ci_text, mean_ci, pair_settings
from ..wiring.loops import add_contest_args, contested_pairs

HELP = "constant speed, IDM, MCTS and PH-MCTS driving the environment's car, per driver"
QUICK_HELP = "2 pairs, 1 s episodes, 1,000 iterations per plan"
DEFAULT_PAIRS = 30
TIMING_KEYS = ("wall_time_s",)
PREDICTORS = ("learned", "noisy-gt", "constant-velocity")
"""The shipped ensemble, the paper's noisy ground truth (of the other's plan), and the
constant-velocity predictor of :mod:`phmcts.env.predictors`: INTERPRET's closed-loop
question, which predictor makes the planner drive best."""
METRICS = ("ego_realised_reward", "ego_time_to_clear_s", "ego_progress_m",
           "ego_max_abs_accel", "ego_max_abs_jerk", "min_ttc_s", "ego_min_ttc_traffic_s",
           "collisions", "at_fault")


def add_args(p, positive_int) -> None:
    from ..wiring.vocabulary import budget
    p.add_argument("--policies", default="constant-speed,idm,mcts,ph-mcts", metavar="LIST")
    p.add_argument("--drivers", default="ph-mcts,idm,log", metavar="LIST")
    p.add_argument("--predictors", default="learned", metavar="LIST",
                   help="what guides the PH-MCTS driver (and the PH-MCTS policy): "
                        f"{', '.join(PREDICTORS)}; each a row of its own (the other "
                        "drivers plan nothing: the shipped ensemble alone)")
    p.add_argument("--gamma-ego", type=float, default=0.5, metavar="G")
    p.add_argument("--gamma-opponent", type=float, default=0.5, metavar="G",
                   help="the PH-MCTS driver's")
    p.add_argument("--iterations", type=budget, default=30000, help="per plan")
    p.add_argument("--duration", type=float, default=8.0, metavar="S")
    add_contest_args(p)


def build(args) -> tuple[dict, list[dict]]:
    from planner.game.config import DRIVERS

    from ..env.policies import POLICIES
    from ..wiring.vocabulary import choices
    policies = choices(args.policies, POLICIES, "policies")
    drivers = choices(args.drivers, DRIVERS, "drivers")
    predictors = choices(args.predictors, PREDICTORS, "predictors")
    for g in (args.gamma_ego, args.gamma_opponent):
        if not (np.isfinite(g) and 0 <= g <= 1):
            raise DataError("--gamma-ego and --gamma-opponent must be in [0, 1]")
    if not 0 < args.duration <= 60:
        raise DataError("--duration must be in (0, 60] s")
    duration, its = args.duration, args.iterations
    if args.quick:
        args.pairs, args.seeds, duration, its = min(args.pairs, 2), 1, min(duration, 1.0), \
            min(its, 1000)
    pairs = contested_pairs(args)
    settings = pair_settings(args, args.pairs, pairs) | {
        "policies": policies, "drivers": drivers, "predictors": predictors,
        "gamma_ego": args.gamma_ego,
        "gamma_opponent": args.gamma_opponent, "iterations": its, "duration_s": duration,
        "traffic": args.traffic, "max_gap_s": args.max_gap}
    jobs = [{"pair": p, "pair_index": i, "seed": s, "policy": pol, "driver": d,
             "data_root": args.data_root, "scenario": args.scenario,
             "checkpoint": args.checkpoint, "iterations": its, "duration_s": duration,
             "gamma_ego": args.gamma_ego, "gamma_opponent": args.gamma_opponent,
             "traffic": args.traffic, "predictor": h}
            for i, p in enumerate(pairs) for s in range(args.seeds) for d in drivers
            for h in (predictors if d == "ph-mcts" else ["learned"]) for pol in policies]
    return settings, jobs


def run_job(job: dict) -> dict:
    import torch

    from ..env import InteractionEnv
    from ..env.policies import play, policy
    torch.set_num_threads(1)
    env = InteractionEnv(
        data_root=job["data_root"], scenario=job["scenario"], pairs=[job["pair"]],
        opponent=job["driver"], gamma_ego=job["gamma_ego"],
        gamma_opponent=job["gamma_opponent"], duration_s=job["duration_s"],
        iterations=job["iterations"], traffic="none" if job["traffic"] == "none"
        else "replay", traffic_view=job["traffic"], **_guide(job))
    t0 = time.perf_counter()
    try:
        steps, term, info = play(env, policy(job["policy"]), {
            "episode": 0, "loop_seed": job["seed"] * 10007 + job["pair_index"]})
    finally:
        env.close()
    return {k: job[k] for k in ("pair_index", "seed", "policy", "driver")} | {
        "predictor": job.get("predictor", "learned"),
        **episode_record(steps, term, info), "wall_time_s": round(time.perf_counter() - t0, 3)}


def episode_record(steps: int, terminated: bool, info: dict) -> dict:
    """An episode's record of :data:`METRICS` (from its last ``info``), as
    :func:`aggregate` reads it."""
    out = info["outcome"]
    return {"steps": steps, "terminated": terminated, "cleared": bool(info["cleared"]),
            **{k: out[k] for k in METRICS}}


def _guide(job: dict) -> dict:
    """The environment's options for the job's predictor (``prediction`` where the
    PH-MCTS policy reads the ensemble's view of the other car)."""
    h, planned = job.get("predictor", "learned"), job["policy"] == "ph-mcts"
    if h == "noisy-gt":
        return {"heuristic": "noisy-gt"}
    if h == "constant-velocity":
        from ..env.predictors import constant_velocity
        return {"predictor": constant_velocity, "prediction": planned}
    return {"checkpoint": job["checkpoint"], "prediction": planned}


def _row(r: dict) -> str:
    """A record's driver row: the driver, and its predictor where not the ensemble."""
    h = r.get("predictor", "learned")
    return r["driver"] if h == "learned" else f"{r['driver']} ({h})"


def aggregate(records: list[dict], settings: dict) -> dict:
    out = {}
    rows_of = list(dict.fromkeys(_row(r) for r in records))
    for d in rows_of:
        for pol in settings["policies"]:
            rows = [r for r in records if _row(r) == d and r["policy"] == pol]
            if not rows:
                continue
            cell = {}
            for m in METRICS + ("cleared",):
                vals = [np.nan if r[m] is None else float(r[m]) for r in rows]
                s = mean_ci(vals)
                finite = [v for v in vals if np.isfinite(v)]
                cell[m] = s | {"median": float(np.median(finite)) if finite else None}
            out.setdefault(d, {})[pol] = cell
    return {"by_driver": out}


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"]["by_driver"], doc["settings"]
    save(plot_baselines(s), out / "baselines.png")
    lines = ["# Environment baselines", "", f"Command: `{doc['command']}`", "",
             f"{st['n_pairs']} contested pairs of {st['scenario']} ({st['split']} files); "
             f"the controlled car the leader at gamma {st['gamma_ego']:g}; the PH-MCTS "
             f"driver at {st['gamma_opponent']:g}; {st['duration_s']:g} s episodes, "
             f"{st['iterations']} iterations per plan; traffic view {st['traffic']}. "
             "Mean ± 95% over pairs.", "", *table_lines(s), "", "![baselines](baselines.png)"]
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text


def table_lines(s: dict) -> list[str]:
    """The outcome table of :func:`aggregate`'s ``by_driver`` (markdown lines), a row a
    driver and policy."""
    lines = ["| driver | policy | ego realised reward | time to clear [s] | cleared | "
             "max abs jerk | min TTC [s] | collisions | at fault |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for d, by in s.items():
        for pol, c in by.items():
            lines.append(f"| {d} | {pol} | {ci_text(c['ego_realised_reward'])} | "
                         f"{ci_text(c['ego_time_to_clear_s'])} | {ci_text(c['cleared'])} | "
                         f"{ci_text(c['ego_max_abs_jerk'], '.1f')} | "
                         f"{ci_text(c['min_ttc_s'])} | {ci_text(c['collisions'], '.3f')} | "
                         f"{ci_text(c['at_fault'], '.3f')} |")
    return lines


def plot_baselines(s: dict, ax=None):
    """The ego's realised reward by policy, one group of bars a driver (95% intervals)."""
    import matplotlib.pyplot as plt
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 3.5))
    drivers = list(s)
    policies = sorted({p for by in s.values() for p in by}, key=lambda p: p)
    w = 0.8 / max(len(policies), 1)
    for j, pol in enumerate(policies):
        m = [s[d].get(pol, {}).get("ego_realised_reward", {}).get("mean") or np.nan
             for d in drivers]
        e = [s[d].get(pol, {}).get("ego_realised_reward", {}).get("ci95") or 0.0
             for d in drivers]
        ax.bar(np.arange(len(drivers)) + (j - (len(policies) - 1) / 2) * w, m, w, yerr=e,
               label=pol, capsize=2)
    ax.set_xticks(range(len(drivers)), drivers)
    ax.set_ylabel("ego realised reward")
    ax.set_xlabel("the other car's driver")
    ax.legend(fontsize=8, ncols=2)
    return ax.figure
