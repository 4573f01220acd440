"""``phmcts experiment inference-value``: does reading the other driver pay? (issue 44)

Every contested pair (:func:`phmcts.wiring.loops.contested_pairs`) is run in closed loop, for each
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

import numpy as np

from data.contest import free_drive_gap_s
from data.errors import DataError

from ..wiring.vocabulary import (PRESETS, add_driver_arg, add_jerk_arg, add_law_source_args,
    inference_config, loop_law)
from ..wiring.planning import replaced_outcome
from .common import pair_settings
from ..wiring.loops import (EXPECTED, add_loop_args, contested_pairs, loop_budget, run_loop,
    step_times)
from .value_summary import ROLES, aggregate, report

__all__ = ["HELP", "QUICK_HELP", "DEFAULT_PAIRS", "MODES", "TIMING_KEYS", "add_args", "build",
           "run_job", "aggregate", "report"]  # the experiment's five parts (report's module
# value_summary holds the statistics)

HELP = "the ego's outcome when it infers the opponent's gamma, knows it, or holds 0.5"
QUICK_HELP = "2 pairs, 1 seed, 1 draw, 3 s loops of 2,000 iterations per plan"
DEFAULT_PAIRS = 30
MODES = ("infer", "oracle", "fixed")
TIMING_KEYS = ("wall_time_s", "ego_step_ms_median", "ego_step_ms_p99",
               "opponent_step_ms_median", "inference_ms_median")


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
    add_jerk_arg(p)
    p.add_argument("--roles", metavar="LIST",
                   help="which driver of each pair the ego is: leader, follower or both "
                        "(default: leader; with --opponent-driver log: leader,follower)")
    p.add_argument("--ego-gammas", default="0.5", metavar="LIST",
                   help="with --opponent-driver log: the ego's gammas (default 0.5)")
    p.add_argument("--held-gammas", metavar="LIST",
                   help="more fixed beliefs, one loop each (default with --opponent-driver "
                        "log: 0,0.25,0.75,1, so the best fixed gamma in hindsight is a bound; "
                        "none: no more)")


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
        g = [] if (text or "").strip().lower() == "none" else \
            [float(t) for t in (text or "").split(",") if t.strip()]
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
    log = args.opponent_driver != "ph-mcts"  # a driver with no gamma: IDM or a human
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
        raise DataError(f"--opponent-driver {args.opponent_driver} needs --heuristic "
                        "learned (a driver who does not plan has no plan to view noisily)")
    pairs = contested_pairs(args)
    inf = inference_config(args)
    inference = {"law": inf.law, "searches": inf.searches}
    settings = pair_settings(args, args.pairs, pairs) | {
        "presets": [] if log else presets, "draws": 0 if log else draws, "modes": modes,
        "gamma_pairs": [] if log else [list(g) for g in extra],
        "roles": roles, "opponent_driver": args.opponent_driver,
        "heuristic": args.heuristic, "iterations": its, "duration_s": duration,
        "max_gap_s": args.max_gap, "inference": inference} | (
            {"jerk_limit": args.jerk_limit} if args.jerk_limit else {})
    if log:
        settings["ego_gammas"] = _gamma_list(args.ego_gammas, "--ego-gammas")
    jobs = [{"pair": p, "pair_index": i, "seed": s, "mode": mode, "role": role,
             "opponent_driver": args.opponent_driver, "data_root": args.data_root,
             "checkpoint": args.checkpoint, "heuristic": args.heuristic, "iterations": its,
             "duration_s": duration, "inference": inference,
             "law_checkpoint": args.law_checkpoint, "jerk_limit": args.jerk_limit} | g
            for i, p in enumerate(pairs) for s in range(args.seeds) for role in roles
            for g in (_log_gammas(settings["ego_gammas"], role, args.opponent_driver) if log else
                      _gamma_pairs(presets, draws, i, inf.candidates, extra))
            for mode in modes]
    return settings, jobs


def _log_gammas(gammas: list[float], role: str, driver: str = "log") -> list[dict]:
    """Against a driver with no gamma (a recorded human, IDM): the ego's gammas; the
    other's a placeholder (0.5) the loop never plans with."""
    return [{"group": f"{driver}-{role}", "gamma_ego": g, "gamma_opponent": 0.5}
            for g in gammas]


def run_job(job: dict) -> dict:
    from planner.inference.inference import InferenceConfig
    from planner.loop.closed_loop import SimConfig
    from planner.loop.outcomes import pair_outcome
    belief, held = _belief(job["mode"])
    driver = job.get("opponent_driver", "ph-mcts")
    sim = SimConfig(duration_s=job["duration_s"], iterations=job["iterations"],
                    inference=InferenceConfig(**job["inference"]), belief=belief,
                    held_gamma=held, opponent_driver=driver,
                    jerk_limit=job.get("jerk_limit"))
    law = loop_law(sim.inference, job.get("law_checkpoint")) if belief == "infer" else None
    run = run_loop(job, sim, job["heuristic"], law=law)
    res, scene = run.res, run.scene
    ge, go = run.agents[0].gamma, run.agents[1].gamma
    group = job.get("preset", job.get("group"))
    outcome = pair_outcome(res, run.agents, run.cfg, sim.sim_dt)
    extra = {}
    if driver != "ph-mcts":  # no gamma, no reward at one
        go = outcome["opponent_realised_reward"] = None
    if driver == "log":  # what the replaced human did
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
