"""``phmcts experiment closed-loop``: the paper's three settings over many real pairs.

Every job is one closed loop (:func:`planner.loop.simulate`: both agents PH-MCTS
every 0.1 s, the ego inferring the opponent's gamma) from a mined pair's start state,
for one preset and seed (the loop's seed is ``Generator`` input ``seed * 10007 + pair
index``). Heuristic: the learned predictor on the simulated histories (default) or
``noisy-gt`` (each agent's latest plan re-simulated, 0.4 m noise).

**Which pairs, from when.** Only *contested* pairs, each from its *contested start*
(:func:`data.contest.contested_start`): the latest frame, from the mined start frame back
to 3 s earlier, at which both vehicles move (1 m/s or more), both are 2 s or more from the
interaction point, and speeding up freely at 1 m/s^2 they would reach it within
``--max-gap`` seconds (default 0.3) of each other. Elsewhere one of them clears the point
before the other arrives, nobody has to give way, and the gammas cannot decide who passes
first: from the mined frames (2.5 s before the first human arrival) the entering driver,
crept up slowly to the yield line, just accelerates through, whatever its courtesy. The
rule reads only the start state, never an outcome.

Reported per preset: the collision rate, who passed first against the preset's
expectation (``courteous-ego``: the opponent; the others: the ego), against the
free-drive arrival order and against the recorded order (who of the two humans
reached the interaction point first), the minimum distance, the absolute error of the gamma
estimate every 0.5 s, when it converged (stays within 0.1 of the truth), and the ego's
planner as a joint predictor in the loop (:meth:`planner.loop.SimResult.joint_errors`:
the inferred and the predicted opponent positions against the simulated ones), and
the share of loops that hit a vehicle the world replays from the log (at all, and not
from behind; the planners see the traffic as ``--traffic`` says,
:mod:`planner.loop.loop_traffic`). And
pair by pair (:func:`by_pair`): whether every run of every preset passed in the expected
order, without a collision, and converged by 1.5 s where the estimate should settle
(``courteous-opponent``, ``both-egoistic``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from data.contest import free_drive_gap_s
from data.outputs import write_text
from data.plotting import new_axes, save
from planner.game.config import BELIEF_BY_S, BELIEF_TOL

from ..wiring import online
from ..wiring.vocabulary import (INFERENCE_SWITCHES, PRESETS, add_inference_args, belief_of,
    inference_config, loop_law)
from .common import ci_text as _ci, mean_ci, pair_settings
from ..wiring.loops import (EXPECTED, add_loop_args, contested_pairs, loop_budget, run_loop,
    step_times)

HELP = "the three presets in closed loop: collisions, who passes first, gamma inference"
QUICK_HELP = "2 pairs, 1 seed, 3 s loops of 2,000 iterations per plan"
DEFAULT_PAIRS = 10
TIMING_KEYS = ("wall_time_s", "ego_step_ms_median", "ego_step_ms_p99", "opponent_step_ms_median",
               "inference_ms_median")
# who passes first in the paper's three settings
GRID_S = 0.5
CONVERGE = ("courteous-opponent", "both-egoistic")  # presets whose estimate should settle
JOINT_KEYS = ("inferred_ade", "inferred_fde", "prediction_ade", "prediction_fde")
TRAFFIC_KEYS = ("traffic_collisions", "traffic_collisions_at_fault", "traffic_contacts")


def add_args(p, positive_int) -> None:
    p.add_argument("--presets", default=",".join(EXPECTED), help="comma list of presets")
    add_loop_args(p)
    add_inference_args(p)


def build(args) -> tuple[dict, list[dict]]:
    presets, duration, its = loop_budget(args, 2, 3.0)
    gap = args.max_gap
    pairs = contested_pairs(args)
    inf = inference_config(args)
    inference = {k: getattr(inf, k) for k in INFERENCE_SWITCHES}
    belief = belief_of(args)
    settings = pair_settings(args, args.pairs, pairs) | {
        "presets": presets, "heuristic": args.heuristic, "iterations": its,
        "duration_s": duration, "max_gap_s": gap, "inference": inference} | (
        belief if belief["belief"] != "infer" else {})  # earlier runs' settings: infer
    jobs = [{"pair": p, "pair_index": i, "seed": s, "preset": name, "data_root":
             args.data_root, "checkpoint": args.checkpoint, "heuristic": args.heuristic,
             "iterations": its, "duration_s": duration, "inference": inference,
             "law_checkpoint": args.law_checkpoint} | belief
            for i, p in enumerate(pairs) for s in range(args.seeds) for name in presets]
    return settings, jobs


def run_job(job: dict) -> dict:
    from planner.loop.closed_loop import SimConfig, loop_joint
    from planner.inference.inference import InferenceConfig
    ge, go = PRESETS[job["preset"]]
    from planner.loop.outcomes import pair_outcome
    sim = SimConfig(duration_s=job["duration_s"], iterations=job["iterations"],
                    inference=InferenceConfig(**job["inference"]),
                    belief=job.get("belief", "infer"), held_gamma=job.get("held_gamma"))
    run = run_loop(job, sim, job["heuristic"],
                   law=loop_law(sim.inference, job.get("law_checkpoint")))
    res, fd, scene, wall, cfg = run.res, run.fd, run.scene, run.wall_s, run.cfg
    grid = np.arange(0.0, job["duration_s"] + 1e-9, GRID_S)
    err = np.abs(np.interp(grid, res.t, res.gamma_estimate) - go)
    err[grid > res.t[-1] + 1e-9] = np.nan  # the loop ended early (a path's end)
    gap = free_drive_gap_s(scene.pair, fd.tracks, scene.speed_limit_mps, road_map=fd.road_map)
    joint = loop_joint(res, cfg, sim)
    return {k: job[k] for k in ("pair_index", "seed", "preset")} | {
        "gamma_ego": ge, "gamma_opponent": go, "collision": bool(res.collision),
        "min_distance_m": round(float(res.min_distance_m), 4),
        "stop_violations": int(res.stop_violations),
        "max_lateral_accel_mps2": round(res.max_lateral_accel(
            (scene.ego.path, scene.opponent.path)), 3),
        "tail_steps": cfg.reward.tail_steps,
        "first_through": res.first_through, "expected_first": EXPECTED[job["preset"]],
        "free_first": "opponent" if gap < 0 else "ego", "free_gap_s": round(float(gap), 4),
        "recorded_first": scene.pair.recorded_first,
        "converged_at_s": res.converged_at_s(BELIEF_TOL), "steps": int(len(res.t) - 1),
        "gamma_error": [None if not np.isfinite(e) else round(float(e), 4) for e in err],
        "final_estimate": round(float(res.gamma_estimate[-1]), 4), "wall_time_s": wall,
        **step_times(res), "traffic": len(res.traffic_ids),
        "calibration": online.summary(run.calibration),
        **{k: res.traffic_outcome[k] for k in TRAFFIC_KEYS},
        **pair_outcome(res, run.agents, cfg, sim.sim_dt),
        "joint": {f"{k}_{m.lower()}": None if v is None else v[m]
                  for k, v in joint.items() for m in ("ADE", "FDE")}}


def _most(x) -> str:
    """A report cell of a maximum over loops (``n/a`` for records made before it)."""
    return "n/a" if x is None else f"{x:.2f}"


def _share(rows, test) -> dict:
    return mean_ci([float(test(r)) for r in rows])


def by_pair(records: list[dict], presets: list[str], files: list[int]) -> list[dict]:
    """Per pair (``files[pair_index]`` its track file), per preset: runs, collisions,
    runs with the expected order and runs converged by 1.5 s; ``paper_order``: every
    run of every preset in the expected order; ``meets``: that, no collision, and every
    run of the ``CONVERGE`` presets converged by 1.5 s (the issue's acceptance, pair by
    pair)."""
    out = []
    for i in sorted({r["pair_index"] for r in records}):
        rows = [r for r in records if r["pair_index"] == i]
        cells = {}
        for name in presets:
            rs = [r for r in rows if r["preset"] == name]
            cells[name] = {
                "runs": len(rs), "collisions": sum(r["collision"] for r in rs),
                "as_expected": sum(r["first_through"] == r["expected_first"] for r in rs),
                "converged_by": sum(r["converged_at_s"] is not None
                                    and r["converged_at_s"] <= BELIEF_BY_S + 1e-9 for r in rs)}
        order = all(c["runs"] and c["as_expected"] == c["runs"] for c in cells.values())
        meets = order and all(
            c["collisions"] == 0 and (n not in CONVERGE or c["converged_by"] == c["runs"])
            for n, c in cells.items())
        out.append({"pair_index": i, "file": files[i], "presets": cells,
                    "paper_order": order, "meets": meets})
    return out


def aggregate(records: list[dict], settings: dict) -> dict:
    out = {}
    n_grid = int(round(settings["duration_s"] / GRID_S)) + 1
    for name in settings["presets"]:
        rows = [r for r in records if r["preset"] == name]
        if not rows:
            continue
        err = np.array([[np.nan if e is None else e for e in r["gamma_error"][:n_grid]]
                        for r in rows], dtype=float)
        conv = [r["converged_at_s"] for r in rows if r["converged_at_s"] is not None]
        out[name] = {
            "runs": len(rows), "gammas": [rows[0]["gamma_ego"], rows[0]["gamma_opponent"]],
            "expected_first": EXPECTED[name],
            "collision_rate": _share(rows, lambda r: r["collision"]),
            "stop_violations": sum(r.get("stop_violations", 0) for r in rows),
            "max_lateral_accel_mps2": max((r["max_lateral_accel_mps2"] for r in rows
                                           if "max_lateral_accel_mps2" in r), default=None),
            "as_expected": _share(rows, lambda r: r["first_through"] == r["expected_first"]),
            "as_free_order": _share(rows, lambda r: r["first_through"] == r["free_first"]),
            "as_recorded": _share(rows, lambda r: r["first_through"] == r["recorded_first"]),
            "first": {w: sum(r["first_through"] == w for r in rows)
                      for w in ("ego", "opponent", "none")},
            "min_distance_m": mean_ci([r["min_distance_m"] for r in rows]),
            "gamma_error": [mean_ci(col) for col in err.T],
            "converged_by_1_5_s": _share(rows, lambda r: r["converged_at_s"] is not None
                                         and r["converged_at_s"] <= BELIEF_BY_S + 1e-9),
            "converged_share": _share(rows, lambda r: r["converged_at_s"] is not None),
            "convergence_time_s": mean_ci(conv),
            "joint": {k: mean_ci([r["joint"][k] for r in rows if r["joint"][k] is not None])
                      for k in JOINT_KEYS},
            "traffic_hit": _share(rows, lambda r: r.get("traffic_collisions", 0) > 0),
            "traffic_hit_at_fault": _share(
                rows, lambda r: r.get("traffic_collisions_at_fault", 0) > 0),
            "joint_inferred_better": _share(
                [r for r in rows if r["joint"]["inferred_ade"] is not None],
                lambda r: r["joint"]["inferred_ade"] < r["joint"]["prediction_ade"])}
    pairs = by_pair(records, settings["presets"], [p["file"] for p in settings["pairs"]])
    return {"by_preset": out, "grid_s": GRID_S, "by_pair": pairs,
            "pairs_paper_order": sum(p["paper_order"] for p in pairs),
            "pairs_meeting": sum(p["meets"] for p in pairs)}


def plot_gamma_error(summary: dict, ax=None):
    ax = new_axes(ax, (7, 4.5))
    for name, s in summary["by_preset"].items():
        t = np.arange(len(s["gamma_error"])) * summary["grid_s"]
        mu = np.array([c["mean"] if c["n"] else np.nan for c in s["gamma_error"]], float)
        ci = np.array([c["ci95"] if c["n"] else np.nan for c in s["gamma_error"]], float)
        ax.plot(t, mu, "-o", ms=3, label=f"{name} (true {s['gammas'][1]})")
        ax.fill_between(t, mu - ci, mu + ci, alpha=0.2)
    ax.axhline(BELIEF_TOL, color="black", ls="--", lw=1, label=f"tolerance {BELIEF_TOL}")
    ax.axvline(BELIEF_BY_S, color="grey", ls=":", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|gamma estimate - truth|")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def plot_first(summary: dict, ax=None):
    ax = new_axes(ax, (6, 4))
    names = list(summary["by_preset"])
    bottom = np.zeros(len(names))
    for who, color in (("ego", "tab:blue"), ("opponent", "tab:red"), ("none", "grey")):
        n = np.array([summary["by_preset"][m]["first"][who] for m in names], float)
        ax.bar(names, n, bottom=bottom, color=color, label=f"{who} first")
        bottom += n
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    return ax


def _pair_lines(s: dict) -> list[str]:
    presets = list(s["by_preset"])
    conv = [n for n in presets if n in CONVERGE]
    lines = ["## Pair by pair", "",
             f"Runs in the expected order per preset, runs converged by {BELIEF_BY_S} s in "
             f"{', '.join(conv) or '–'}; a pair *meets* the acceptance when all its runs "
             f"do and none collides: {s['pairs_meeting']} of {len(s['by_pair'])} pairs "
             f"(the expected order in every run: {s['pairs_paper_order']}).", "",
             "| pair | file | " + " | ".join(f"{n} first" for n in presets) + " | "
             + " | ".join(f"{n} by {BELIEF_BY_S} s" for n in conv) + " | collisions | meets |",
             "| --- |" + " --- |" * (len(presets) + len(conv) + 3)]
    for p in s["by_pair"]:
        c = p["presets"]
        lines.append(f"| {p['pair_index']} | {p['file']:03d} | "
                     + " | ".join(f"{c[n]['as_expected']}/{c[n]['runs']}" for n in presets)
                     + " | " + " | ".join(f"{c[n]['converged_by']}/{c[n]['runs']}"
                                          for n in conv)
                     + f" | {sum(x['collisions'] for x in c.values())} | "
                     f"{'yes' if p['meets'] else 'no'} |")
    return lines


def _error_lines(s: dict) -> list[str]:
    """The gamma estimate's error every ``grid_s`` seconds, one row per preset."""
    lines = ["## Gamma-estimate error over time (mean ± 95% interval)", ""]
    for name, p in s["by_preset"].items():
        cells = [_ci(c) for c in p["gamma_error"]]
        if name == next(iter(s["by_preset"])):
            times = (f"{k * s['grid_s']:g} s" for k in range(len(cells)))
            lines += ["| preset | " + " | ".join(times) + " |",
                      "| --- |" + " --- |" * len(cells)]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines + ["", "![gamma error](gamma_error.png)"]


def _joint_lines(s: dict) -> list[str]:
    """The ego's planner as a joint predictor in the loop, one row per preset."""
    lines = ["## The ego's planner as a joint predictor in the loop", "",
             "At every step, the opponent positions 0.5 ... 2.5 s ahead in the ego's joint "
             "plan (*inferred*) and in its heuristic's most probable mode (*prediction*) "
             "against where the simulated opponent then was; mean per loop, then mean ± "
             "95% interval over loops.", "",
             "| preset | inferred ADE | inferred FDE | prediction ADE | prediction FDE | "
             "inferred better |", "| --- | --- | --- | --- | --- | --- |"]
    for name, p in s["by_preset"].items():
        j = p["joint"]
        lines.append(f"| {name} | " + " | ".join(_ci(j[k], ".3f") for k in JOINT_KEYS)
                     + f" | {_ci(p['joint_inferred_better'])} |")
    return lines


def _calibration_text(doc: dict) -> str:
    """``, calibrated online (...)`` where the loops' predictions were (else empty)."""
    cals = [r["calibration"] for r in doc["records"]
            if r.get("calibration", {}).get("kind") == "online"]
    if not cals:
        return ""
    med = {k: float(np.median([c[k] for c in cals]))
           for k in ("warm_updates", "loop_updates", "factor90_mean")}
    return (f", every prediction calibrated online (median per loop: "
            f"{med['warm_updates']:.0f} resolved predictions of the file before the start, "
            f"{med['loop_updates']:.0f} in the loop, mean 90% factor "
            f"{med['factor90_mean']:.2f} at the end)")


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"], doc["settings"]
    save(plot_gamma_error(s), out / "gamma_error.png")
    save(plot_first(s), out / "first_through.png")
    wall = mean_ci([t["wall_time_s"] for t in timings])
    step = {k: mean_ci([t[k] for t in timings if t.get(k) is not None])
            for k in TIMING_KEYS[1:]}
    lines = ["# Closed-loop experiment", "", f"Command: `{doc['command']}`", "",
             f"{st['n_pairs']} contested pairs of {st['scenario']} ({st['split']} files; "
             f"contested starts, free-drive arrival gap <= {st['max_gap_s']} s) x "
             f"{st['seeds']} seeds; {st['heuristic']} heuristic, {st['iterations']} "
             f"iterations per plan, "
             f"{st['duration_s']} s loops; {_ci(wall, '.1f')} s wall per loop. Per loop "
             f"(mean ± 95% over loops, ms): the ego's step median "
             f"{_ci(step['ego_step_ms_median'], '.0f')} (p99 "
             f"{_ci(step['ego_step_ms_p99'], '.0f')}), of which inference "
             f"{_ci(step['inference_ms_median'], '.0f')}; the opponent's step median "
             f"{_ci(step['opponent_step_ms_median'], '.0f')}.", "",
             "| preset (gamma ego, opponent) | runs | collisions | stop lines passed "
             "unstopped | most lateral accel [m/s^2] | first as expected | "
             "ego / opponent / none first | first as the free-drive order | "
             "first as recorded | "
             f"min distance [m] | converged by {BELIEF_BY_S} s | converged at all | "
             "convergence time [s] |", "| --- |" + " --- |" * 12]
    for name, p in s["by_preset"].items():
        f = p["first"]
        lines.append(
            f"| {name} ({p['gammas'][0]}, {p['gammas'][1]}) | {p['runs']} | "
            f"{_ci(p['collision_rate'])} | {p.get('stop_violations', 0)} | "
            f"{_most(p.get('max_lateral_accel_mps2'))} | "
            f"{_ci(p['as_expected'])} ({p['expected_first']}) | "
            f"{f['ego']} / {f['opponent']} / {f['none']} | {_ci(p['as_free_order'])} | "
            f"{_ci(p['as_recorded'])} | "
            f"{_ci(p['min_distance_m'])} | {_ci(p['converged_by_1_5_s'])} | "
            f"{_ci(p['converged_share'])} | {_ci(p['convergence_time_s'])} |")
    lines += ["", f"Traffic: the planners see the other recorded vehicles as "
              f"`{st.get('traffic', 'none')}`{_calibration_text(doc)}; the world replays "
              "them from the log. Loops "
              "that hit a replayed vehicle (at all / at fault: neither run into from behind "
              "nor standing):", "",
              "| preset | hit traffic | hit traffic, at fault |", "| --- | --- | --- |"]
    lines += [f"| {name} | {_ci(p['traffic_hit'])} | {_ci(p['traffic_hit_at_fault'])} |"
              for name, p in s["by_preset"].items() if "traffic_hit" in p]
    lines += ["", "![who passed first](first_through.png)", ""] + _pair_lines(s) + [
              ""] + _error_lines(s) + [""] + _joint_lines(s)
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text
