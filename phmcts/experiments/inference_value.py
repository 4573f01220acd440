"""``phmcts experiment inference-value``: does reading the other driver pay? (issue 44)

Every contested pair (:func:`.loops.contested_pairs`) is run in closed loop, for each
gamma pair (the three presets, and ``--draws`` pairs drawn per pair from the prior: each
gamma uniform on the inference's candidate grid, drawn from ``Generator([44, pair index,
draw])``, so the draws read no outcome) and each *belief* of the ego
(:data:`planner.inference.BELIEFS`): ``infer`` (Algorithm 3, the default loop),
``oracle`` (the opponent's true gamma from the start) and ``fixed`` (the prior's mean,
0.5, throughout). The loop's seed is the same in every mode, so the comparisons are
paired: Sunberg, Ho & Kochenderfer's (2017) test of an inferring planner against an
omniscient one and one that does not infer, by the ego's outcome.

Each record holds the loop's outcome (:func:`planner.loop.outcomes.pair_outcome`: the
realised rewards at the true gammas, egoisms, welfare, time to clear, progress,
comfort, time to collision, collisions and fault). The summary, over all gamma pairs
and per group (each preset, ``drawn``):

* ``modes.<mode>.<metric>``: ``{mean, ci95, median, n}`` over loops;
* ``regret.<infer|fixed>.<metric>``: ``oracle - mode`` per paired loop, mean and 95%
  interval;
* ``value_of_inference.<ego_realised_reward|welfare>``: the gap ``V_oracle - V_fixed``
  (``gap``, ``gap_ci95``) and the share of it inference closes, ``(V_infer - V_fixed) /
  (V_oracle - V_fixed)`` (``share``; ``ci95``: the 2.5 and 97.5 percentiles of a paired
  bootstrap over pairs, 2,000 resamples from ``Generator(0)``); ``significant``: whether
  the gap's interval excludes 0 (the share means little where it does not);
* ``paper_order`` (presets): the share of loops in the paper's expected order per mode,
  and ``same_first``: the share where who passed first is the oracle's.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from data.contest import free_drive_gap_s
from data.errors import DataError
from data.outputs import write_text
from data.plotting import new_axes, save

from ..vocabulary import (PRESETS, add_driver_arg, add_law_source_args, inference_config,
                          loop_law)
from ..planning import replaced_outcome
from .common import ci_text, mean_ci, pair_settings
from .loops import EXPECTED, add_loop_args, contested_pairs, loop_budget, run_loop, step_times

HELP = "the ego's outcome when it infers the opponent's gamma, knows it, or holds 0.5"
QUICK_HELP = "2 pairs, 1 seed, 1 draw, 3 s loops of 2,000 iterations per plan"
DEFAULT_PAIRS = 30
MODES = ("infer", "oracle", "fixed")
ROLES = ("leader", "follower")
TIMING_KEYS = ("wall_time_s", "ego_step_ms_median", "ego_step_ms_p99",
               "opponent_step_ms_median", "inference_ms_median")
METRICS = ("ego_realised_reward", "opponent_realised_reward", "ego_egoism",
           "opponent_egoism", "welfare", "ego_time_to_clear_s", "opponent_time_to_clear_s",
           "ego_progress_m", "ego_max_abs_accel", "ego_rms_accel", "ego_max_abs_jerk",
           "ego_rms_jerk", "min_ttc_s", "collisions", "at_fault", "opponent_collisions",
           "opponent_at_fault", "min_distance_m")
VALUE_METRICS = ("ego_realised_reward", "welfare")
BOOTSTRAP = 2000


def add_args(p, positive_int) -> None:
    p.add_argument("--presets", default=",".join(PRESETS), help="comma list of presets")
    p.add_argument("--draws", type=int, default=4, metavar="N",
                   help="gamma pairs drawn from the prior per pair (default 4; 0: presets only)")
    p.add_argument("--gamma-pairs", default="", metavar="LIST",
                   help="more gamma pairs for every pair, GE/GO,... (e.g. the corners "
                        "0/0,0/1,1/0,1/1; group 'grid')")
    p.add_argument("--modes", default=",".join(MODES), help="comma list of beliefs")
    add_loop_args(p)
    add_law_source_args(p)
    add_driver_arg(p)
    p.add_argument("--roles", metavar="LIST",
                   help="which driver of each pair the ego is: leader, follower or both "
                        "(default: leader; with --opponent-driver log: leader,follower)")
    p.add_argument("--ego-gammas", default="0.5", metavar="LIST",
                   help="with --opponent-driver log: the ego's gammas (default 0.5)")
    p.add_argument("--held-gammas", metavar="LIST",
                   help="more fixed beliefs, one loop each (default with --opponent-driver "
                        "log: 0,0.25,0.75,1, so the best fixed gamma in hindsight is a bound)")


def _modes(text: str, log: bool) -> list[str]:
    modes = [t.strip() for t in text.split(",") if t.strip()]
    if not modes or any(m not in MODES for m in modes) or len(set(modes)) != len(modes):
        raise DataError(f"bad --modes {text!r}: distinct names of {', '.join(MODES)}")
    if log and "oracle" in modes:
        raise DataError("--opponent-driver log: no oracle, a recorded human's gamma has no "
                        "truth (give --modes infer,fixed)")
    return modes


def _gamma_list(text: str | None, what: str) -> list[float]:
    try:
        g = [float(t) for t in (text or "").split(",") if t.strip()]
    except ValueError:
        g = [math.nan]
    if not all(0 <= x <= 1 for x in g) or len(set(g)) != len(g):
        raise DataError(f"bad {what} {text!r}: distinct gammas in [0, 1]")
    return g


def _roles(args, log: bool) -> list[str]:
    text = args.roles or ("leader,follower" if log else "leader")
    roles = [t.strip() for t in text.split(",") if t.strip()]
    if not roles or any(r not in ROLES for r in roles) or len(set(roles)) != len(roles):
        raise DataError(f"bad --roles {text!r}: leader, follower or both")
    return roles


def _belief(mode: str) -> tuple[str, float | None]:
    """``("fixed", 0.25)`` of ``fixed@0.25``; ``(mode, None)`` otherwise."""
    name, _, held = mode.partition("@")
    return name, float(held) if held else None


def _grid(text: str) -> list[tuple[float, float]]:
    """``--gamma-pairs``: ``GE/GO`` items, each gamma in [0, 1], none twice."""
    out = []
    for item in (t.strip() for t in text.split(",") if t.strip()):
        try:
            ge, go = (float(x) for x in item.split("/"))
        except ValueError:
            ge = go = math.nan
        if not (0 <= ge <= 1 and 0 <= go <= 1) or (ge, go) in out:
            raise DataError(f"bad --gamma-pairs item {item!r}: GE/GO, gammas in [0, 1], "
                            "each pair once")
        out.append((ge, go))
    return out


def _gamma_pairs(presets: list[str], draws: int, pair_index: int, grid,
                 extra=()) -> list[dict]:
    """The gamma pairs of one pair: each preset, the ``extra`` ones (group ``grid``),
    then ``draws`` from the prior."""
    out = [{"preset": name} for name in presets]
    out += [{"group": "grid", "draw": k, "gamma_ego": ge, "gamma_opponent": go}
            for k, (ge, go) in enumerate(extra)]
    for d in range(draws):
        g = np.random.default_rng([44, pair_index, d]).choice(np.asarray(grid), 2)
        out.append({"group": "drawn", "draw": d, "gamma_ego": float(g[0]),
                    "gamma_opponent": float(g[1])})
    return out


def build(args) -> tuple[dict, list[dict]]:
    log = args.opponent_driver == "log"
    presets, duration, its = loop_budget(args, 2, 3.0)
    if not 0 <= args.draws <= 100:
        raise DataError(f"--draws takes 0 to 100 gamma pairs, got {args.draws}")
    draws = min(args.draws, 1) if args.quick else args.draws
    modes = _modes(args.modes if not (log and args.modes == ",".join(MODES))
                   else "infer,fixed", log)
    held = _gamma_list(args.held_gammas if args.held_gammas is not None
                       else ("0,0.25,0.75,1" if log else ""), "--held-gammas")
    modes += [f"fixed@{g:g}" for g in held]
    roles = _roles(args, log)
    extra = _grid(args.gamma_pairs)
    if log and args.heuristic == "noisy-gt":
        raise DataError("--opponent-driver log needs --heuristic learned (a recorded human "
                        "has no plan to view noisily)")
    pairs = contested_pairs(args)
    inf = inference_config(args)
    inference = {"law": inf.law, "searches": inf.searches}
    settings = pair_settings(args, args.pairs, pairs) | {
        "presets": [] if log else presets, "draws": 0 if log else draws, "modes": modes,
        "gamma_pairs": [] if log else [list(g) for g in extra],
        "roles": roles, "opponent_driver": args.opponent_driver,
        "heuristic": args.heuristic, "iterations": its, "duration_s": duration,
        "max_gap_s": args.max_gap, "inference": inference}
    if log:
        settings["ego_gammas"] = _gamma_list(args.ego_gammas, "--ego-gammas")
    jobs = [{"pair": p, "pair_index": i, "seed": s, "mode": mode, "role": role,
             "opponent_driver": args.opponent_driver, "data_root": args.data_root,
             "checkpoint": args.checkpoint, "heuristic": args.heuristic, "iterations": its,
             "duration_s": duration, "inference": inference,
             "law_checkpoint": args.law_checkpoint} | g
            for i, p in enumerate(pairs) for s in range(args.seeds) for role in roles
            for g in (_log_gammas(settings["ego_gammas"], role) if log else
                      _gamma_pairs(presets, draws, i, inf.candidates, extra))
            for mode in modes]
    return settings, jobs


def _log_gammas(gammas: list[float], role: str) -> list[dict]:
    """Against a recorded human: the ego's gammas; the human's a placeholder (0.5) the
    loop never plans with."""
    return [{"group": f"log-{role}", "gamma_ego": g, "gamma_opponent": 0.5} for g in gammas]


def run_job(job: dict) -> dict:
    from planner.inference.inference import InferenceConfig
    from planner.loop.closed_loop import SimConfig
    from planner.loop.outcomes import pair_outcome
    belief, held = _belief(job["mode"])
    driver = job.get("opponent_driver", "ph-mcts")
    sim = SimConfig(duration_s=job["duration_s"], iterations=job["iterations"],
                    inference=InferenceConfig(**job["inference"]), belief=belief,
                    held_gamma=held, opponent_driver=driver)
    law = loop_law(sim.inference, job.get("law_checkpoint")) if belief == "infer" else None
    run = run_loop(job, sim, job["heuristic"], law=law)
    res, scene = run.res, run.scene
    ge, go = run.agents[0].gamma, run.agents[1].gamma
    group = job.get("preset", job.get("group"))
    outcome = pair_outcome(res, run.agents, run.cfg, sim.sim_dt)
    extra = {}
    if driver == "log":  # no gamma, no reward of the human; what the replaced one did
        go = outcome["opponent_realised_reward"] = None
        extra["replaced"] = replaced_outcome(scene, len(res.t) - 1, run.agents, run.cfg,
                                             sim.sim_dt)
    gap = free_drive_gap_s(scene.pair, run.fd.tracks, scene.speed_limit_mps,
                           road_map=run.fd.road_map)
    return {k: job[k] for k in ("pair_index", "seed", "mode")} | {
        "role": job.get("role", "leader"), "opponent_driver": driver, "group": group,
        "draw": job.get("draw"), "gamma_ego": ge, "gamma_opponent": go,
        "free_gap_s": round(float(gap), 4), "kind": scene.pair.kind, "rule": scene.pair.rule,
        "first_through": res.first_through, "expected_first": EXPECTED.get(group),
        "collision": bool(res.collision), "min_distance_m": round(float(res.min_distance_m), 4),
        "stop_violations": int(res.stop_violations),
        "final_estimate": round(float(res.gamma_estimate[-1]), 4),
        "converged_at_s": res.converged_at_s(), "steps": int(len(res.t) - 1),
        "wall_time_s": run.wall_s, **step_times(res), **outcome, **extra}


def _key(r: dict) -> tuple:
    return r["pair_index"], r["seed"], r.get("role", "leader"), r["group"], r["draw"], \
        r["gamma_ego"]


def _stats(values) -> dict:
    v = np.asarray([np.nan if x is None else x for x in values], dtype=float)
    out = mean_ci(v)
    out["median"] = float(np.median(v[np.isfinite(v)])) if out["n"] else None
    return out


def _paired(by_mode: dict, a: str, b: str, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """``(pair indices [L], a - b [L])`` over the loops both modes ran (finite only)."""
    keys = sorted(set(by_mode.get(a, {})) & set(by_mode.get(b, {})))
    d = np.array([np.nan if by_mode[a][k][metric] is None or by_mode[b][k][metric] is None
                  else by_mode[a][k][metric] - by_mode[b][k][metric] for k in keys], float)
    pairs = np.array([k[0] for k in keys], int)
    ok = np.isfinite(d)
    return pairs[ok], d[ok]


def _share(by_mode: dict, metric: str) -> dict:
    """The fixed-to-oracle gap of ``metric`` and the share of it inference closes, with
    a paired bootstrap over pairs (see the module docstring)."""
    pi, gap = _paired(by_mode, "oracle", "fixed", metric)
    pj, gain = _paired(by_mode, "infer", "fixed", metric)
    g = mean_ci(gap)
    out = {"gap": g["mean"], "gap_ci95": g["ci95"], "n": g["n"],
           "significant": bool(g["n"] > 1 and abs(g["mean"]) > g["ci95"])}
    if not (g["n"] and len(gain)) or set(pi.tolist()) != set(pj.tolist()):
        return out | {"share": None, "ci95": None}
    pairs = np.unique(pi)
    rng = np.random.default_rng(0)
    ratios = []
    for _ in range(BOOTSTRAP):
        pick = rng.choice(pairs, len(pairs))
        num = np.concatenate([gain[pj == p] for p in pick]).mean()
        den = np.concatenate([gap[pi == p] for p in pick]).mean()
        if den != 0:
            ratios.append(num / den)
    share = float(gain.mean() / gap.mean()) if gap.mean() != 0 else None
    lo, hi = (np.percentile(ratios, [2.5, 97.5]) if ratios else (np.nan, np.nan))
    return out | {"share": share, "ci95": [float(lo), float(hi)]}


def summarise(rows: list[dict], modes: list[str]) -> dict:
    by_mode = {m: {_key(r): r for r in rows if r["mode"] == m} for m in modes}
    out = {"loops": len(rows),
           "modes": {m: {k: _stats([r[k] for r in by_mode[m].values()]) for k in METRICS}
                     for m in modes}}
    if "oracle" in modes:
        out["regret"] = {m: {k: mean_ci(_paired(by_mode, "oracle", m, k)[1]) for k in METRICS}
                         for m in modes if m != "oracle"}
        out["same_first"] = {m: mean_ci([float(r["first_through"] == by_mode["oracle"][k]
                                               ["first_through"]) for k, r in by_mode[m].items()
                                         if k in by_mode["oracle"]]) for m in modes}
    if {"oracle", "fixed", "infer"} <= set(modes):
        out["value_of_inference"] = {k: _share(by_mode, k) for k in VALUE_METRICS}
    fixed = [m for m in modes if m.startswith("fixed")]
    if "oracle" not in modes and len(fixed) > 1:  # (a recorded human): hindsight's bound
        best = max(fixed, key=lambda m: out["modes"][m]["ego_realised_reward"]["mean"] or -1e9)
        out["best_fixed"] = {"mode": best, **{
            f"infer_minus_{name}": {k: mean_ci(_paired(by_mode, "infer", m, k)[1])
                                    for k in METRICS}
            for name, m in (("fixed", "fixed"), ("best_fixed", best)) if "infer" in modes}}
    replaced = [r["replaced"] for r in by_mode[modes[0]].values() if "replaced" in r]
    if replaced:
        out["replaced"] = {k: _stats([h[k] for h in replaced]) for k in replaced[0]}
    exp = [r for r in rows if r["expected_first"] is not None]
    if exp:
        out["paper_order"] = {m: mean_ci([float(r["first_through"] == r["expected_first"])
                                          for r in exp if r["mode"] == m]) for m in modes}
    return out


def aggregate(records: list[dict], settings: dict) -> dict:
    groups = [g for g in settings["presets"] + ["grid", "drawn"] + [f"log-{r}" for r in ROLES]
              if any(r["group"] == g for r in records)]
    return summarise(records, settings["modes"]) | {"by_group": {
        g: summarise([r for r in records if r["group"] == g], settings["modes"])
        for g in groups}}


def plot_gaps(summary: dict, ax=None):
    """The fixed-to-oracle gap (and the infer-to-oracle regret) of the ego's realised
    reward and the welfare, per group, with 95% intervals."""
    ax = new_axes(ax, (7, 4))
    groups = ["all"] + list(summary["by_group"])
    x = np.arange(len(groups))
    for j, (metric, color) in enumerate((("ego_realised_reward", "tab:blue"),
                                         ("welfare", "tab:green"))):
        for k, (mode, hatch) in enumerate((("fixed", ""), ("infer", "//"))):
            cells = [(summary if g == "all" else summary["by_group"][g]).get(
                "regret", {}).get(mode, {}).get(metric, {"mean": None}) for g in groups]
            mu = [c["mean"] if c.get("mean") is not None else np.nan for c in cells]
            ci = [c.get("ci95") or 0.0 for c in cells]
            ax.bar(x + (2 * j + k - 1.5) * 0.2, mu, 0.2, yerr=ci, color=color, hatch=hatch,
                   alpha=0.8, label=f"{metric}: oracle - {mode}")
    ax.axhline(0, color="black", lw=0.8)
    ax.set_xticks(x, groups, fontsize=8)
    ax.set_ylabel("oracle - mode (reward units)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    return ax


def _value_cell(v: dict) -> str:
    gap = f"{v['gap']:+.3f} ± {v['gap_ci95']:.3f}" if v["n"] else "–"
    if v.get("share") is None:
        return f"{gap} | –"
    lo, hi = v["ci95"]
    sig = "" if v["significant"] else " (gap not significant)"
    return f"{gap} | {v['share']:.2f} [{lo:.2f}, {hi:.2f}]{sig}"


def _step_text(records: list[dict], timings: list[dict], mode: str) -> str:
    """``infer 43 ± 1 (inference 17 ± 0)``: the ego's step of ``mode``'s loops."""
    mine = {r["job_index"] for r in records if r["mode"] == mode}
    cell = {k: ci_text(mean_ci([t[k] for t in timings if t["job_index"] in mine]), ".0f")
            for k in ("ego_step_ms_median", "inference_ms_median")}
    return f"{mode} {cell['ego_step_ms_median']} (inference {cell['inference_ms_median']})"


LOG_METRICS = ("ego_realised_reward", "ego_time_to_clear_s", "ego_max_abs_accel",
               "ego_max_abs_jerk", "collisions", "at_fault")


def _log_lines(s: dict) -> list[str]:
    """Against recorded humans: infer against fixed and the best fixed belief in
    hindsight (paired), and the human the ego replaced (empty without such groups)."""
    groups = [(n, g) for n, g in [("all", s)] + list(s["by_group"].items()) if "best_fixed" in g]
    if not groups:
        return []
    lines = ["Against the recorded humans: infer minus fixed (0.5) and minus the best fixed "
             "gamma in hindsight (paired, mean ± 95%), and the human the ego replaced "
             "(from the recording, over the loop's steps):", "",
             "| group | best fixed | " + " | ".join(f"infer - fixed: {k}" for k in LOG_METRICS)
             + " | infer - best: ego reward | replaced: time to clear [s] | replaced: max "
             "abs accel | replaced: max abs jerk |", "|" + " --- |" * (len(LOG_METRICS) + 6)]
    for name, g in groups:
        b, h = g["best_fixed"], g.get("replaced", {})
        lines.append(f"| {name} | {b['mode']} | " + " | ".join(
            ci_text(b["infer_minus_fixed"][k], ".3f") for k in LOG_METRICS)
            + f" | {ci_text(b['infer_minus_best_fixed']['ego_realised_reward'], '.3f')} | "
            + " | ".join(ci_text(h[k], ".2f") if k in h else "–" for k in
                         ("time_to_clear_s", "max_abs_accel", "max_abs_jerk")) + " |")
    return lines + [""]


def report(doc: dict, timings: list[dict], out: Path) -> str:
    s, st = doc["summary"], doc["settings"]
    save(plot_gaps(s), out / "gaps.png")
    lines = ["# Value of inference", "", f"Command: `{doc['command']}`", "",
             f"{st['n_pairs']} contested pairs of {st['scenario']} ({st['split']} files) x "
             f"{st['seeds']} seeds x ({', '.join(st['presets'])} and {st['draws']} drawn "
             f"gamma pairs) x beliefs {', '.join(st['modes'])}; {st['heuristic']} heuristic, "
             f"{st['iterations']} iterations per plan, {st['duration_s']} s loops.", "",
             "| group | loops | belief | ego realised reward | welfare | ego time to clear "
             "[s] | ego max abs jerk | min TTC [s] | ego collisions (with the opponent or "
             "the traffic) | of them at fault | paper's order |",
             "| --- |" + " --- |" * 10]
    for name, g in [("all", s)] + list(s["by_group"].items()):
        for m, c in g["modes"].items():
            order = ci_text(g["paper_order"][m]) if "paper_order" in g else "–"
            lines.append(f"| {name} | {c['welfare']['n']} | {m} | "
                         f"{ci_text(c['ego_realised_reward'], '.3f')} | "
                         f"{ci_text(c['welfare'], '.3f')} | {ci_text(c['ego_time_to_clear_s'])} | "
                         f"{ci_text(c['ego_max_abs_jerk'], '.1f')} | {ci_text(c['min_ttc_s'])} | "
                         f"{ci_text(c['collisions'], '.3f')} | {ci_text(c['at_fault'], '.3f')} | "
                         f"{order} |")
    lines += ["", "The fixed-to-oracle gap (oracle - fixed, paired, mean ± 95%) and the share "
              "of it inference closes, (infer - fixed) / (oracle - fixed), with its paired "
              "bootstrap interval over pairs:", "",
              "| group | ego reward gap | share closed | welfare gap | share closed | "
              "who passed first as the oracle's (infer / fixed) |",
              "| --- | --- | --- | --- | --- | --- |"]
    for name, g in [("all", s)] + list(s["by_group"].items()):
        if "value_of_inference" not in g or "same_first" not in g:
            continue
        v = g["value_of_inference"]
        same = g["same_first"]
        lines.append(f"| {name} | {_value_cell(v['ego_realised_reward'])} | "
                     f"{_value_cell(v['welfare'])} | {ci_text(same['infer'])} / "
                     f"{ci_text(same['fixed'])} |")
    lines += _log_lines(s)
    lines += ["", "The ego's step (median per loop, then mean ± 95% over loops, ms): "
              + ", ".join(_step_text(doc["records"], timings, m) for m in st["modes"]) + ".",
              "", "![oracle minus each belief](gaps.png)", ""]
    text = "\n".join(lines) + "\n"
    write_text(out / "report.md", text)
    return text
