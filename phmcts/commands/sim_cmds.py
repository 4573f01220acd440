"""``phmcts simulate`` (closed loop) and ``phmcts evaluate-joint`` (planner as joint
predictor), with the learned predictor wired in as the planners' heuristic."""

from __future__ import annotations

import json
import time

import numpy as np

from data.constants import FRAME_DT
from data.errors import DataError
from data.outputs import check_file

from ..wiring.vocabulary import (GUIDING, HEURISTICS, PRESETS, add_inference_args,
    add_calibration_arg, add_driver_arg, add_jerk_arg, add_lateral_accel_arg,
    add_traffic_arg, belief_of, budget, inference_config, loop_law)


def add_simulate(sub, positive_int, non_negative_int) -> None:
    p = sub.add_parser("simulate", help="closed loop: both agents planned by PH-MCTS")
    p.add_argument("--data-root", metavar="DIR")
    p.add_argument("--scenario", metavar="NAME")
    p.add_argument("--file", type=non_negative_int, default=0, metavar="F")
    p.add_argument("--pair", type=non_negative_int, default=0, metavar="I")
    p.add_argument("--synthetic", action="store_true",
                   help="the embedded synthetic roundabout (generator seed 0), contested")
    p.add_argument("--contested", action="store_true",
                   help="start the pair at its contested start, as experiment closed-loop")
    p.add_argument("--setting", choices=tuple(PRESETS))
    p.add_argument("--gamma-ego", type=float)
    p.add_argument("--gamma-opponent", type=float)
    p.add_argument("--heuristic", choices=HEURISTICS, default="learned")
    p.add_argument("--iterations", type=budget, default=30000)
    p.add_argument("--duration", type=float, default=8.0, metavar="S")
    p.add_argument("--checkpoint", metavar="PATH")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="PNG")
    p.add_argument("--animate", metavar="GIF|MP4")
    add_traffic_arg(p)
    add_calibration_arg(p)
    add_lateral_accel_arg(p)
    p.add_argument("--agents", type=int, default=2, metavar="M",
                   help="3: the loop of a mined group of three (with --group)")
    p.add_argument("--group", type=non_negative_int, default=None, metavar="I",
                   help="index into the file's mined groups (see `phmcts scenes --agents 3`)")
    add_inference_args(p)
    add_driver_arg(p)
    add_jerk_arg(p)
    p.set_defaults(run=cmd_simulate)


def add_evaluate_joint(sub, positive_int, non_negative_int) -> None:
    p = sub.add_parser("evaluate-joint", help="the planner's inferred opponent trajectory "
                       "versus the ground truth, beside the heuristic's own prediction")
    p.add_argument("--data-root", required=True, metavar="DIR")
    p.add_argument("--scenario", required=True, metavar="NAME")
    p.add_argument("--files", metavar="LIST", help="default: the validation files")
    p.add_argument("--pairs", type=positive_int, default=20)
    p.add_argument("--kinds", metavar="LIST", default="cross,merge",
                   help="the conflicts to score (default the order-open cross,merge; "
                        "diverge,follow: the shared lanes)")
    p.add_argument("--heuristic", choices=GUIDING, default="noisy-gt")
    p.add_argument("--iterations", type=budget, default=30000)
    p.add_argument("--checkpoint", metavar="PATH")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--plot", metavar="PNG", help="the joint modes of one pair (--plot-pair)")
    p.add_argument("--plot-pair", type=non_negative_int, default=0, metavar="I",
                   help="which of the evaluated pairs --plot draws (default 0)")
    p.add_argument("--json", action="store_true")
    from .joint_cmds import add_protocol_args
    add_protocol_args(p, positive_int)
    p.set_defaults(run=cmd_evaluate_joint)


def _gammas(args) -> tuple[float, float]:
    if args.opponent_driver != "ph-mcts":  # a recorded human or IDM has no gamma
        d = args.opponent_driver
        if args.setting or args.gamma_opponent is not None:
            raise DataError(f"--opponent-driver {d}: that driver has no gamma; give "
                            "--gamma-ego G alone")
        if args.gamma_ego is None or not (np.isfinite(args.gamma_ego)
                                          and 0 <= args.gamma_ego <= 1):
            raise DataError(f"--opponent-driver {d} needs --gamma-ego G in [0, 1]")
        return args.gamma_ego, 0.5  # (a placeholder the loop never plans with)
    if args.setting and (args.gamma_ego is not None or args.gamma_opponent is not None):
        raise DataError("give --setting or --gamma-ego/--gamma-opponent, not both")
    if args.setting:
        return PRESETS[args.setting]
    if args.gamma_ego is None or args.gamma_opponent is None:
        raise DataError("give --setting NAME, or both --gamma-ego G and --gamma-opponent G")
    for g in (args.gamma_ego, args.gamma_opponent):
        if not (np.isfinite(g) and 0 <= g <= 1):
            raise DataError(f"gamma must be in [0, 1], got {g}")
    return args.gamma_ego, args.gamma_opponent


def _sim_scene(args):
    from ..wiring import sources
    if args.synthetic or args.data_root is None:
        if args.data_root is not None:
            raise DataError("--synthetic and --data-root exclude each other")
        fd = sources.synthetic_file(0, contested=True)
    else:
        if not args.scenario:
            raise DataError("--scenario is required with --data-root")
        fd = sources.load_file(args.data_root, args.scenario, args.file)
    scene = sources.scene_of(fd, args.pair)
    if not args.contested:
        return fd, scene
    from data.contest import ContestConfig, contested_start
    from data.scene import build_scene
    pair = contested_start(scene.pair, fd.tracks, scene.speed_limit_mps, road_map=fd.road_map)
    if pair is None:
        raise DataError(f"pair {args.pair} of file {args.file:03d} has no contested start "
                        f"(free-drive gap <= {ContestConfig.max_gap_s} s)")
    return fd, build_scene(fd.tracks, pair, fd.road_map)


def cmd_simulate(args) -> int:
    from planner.loop.closed_loop import simulate

    from ..wiring import adapters, online, planning
    ge, go = _gammas(args)
    if not 0 < args.duration <= 60:
        raise DataError("--duration must be in (0, 60] s")
    if args.plot:
        check_file(args.plot, what="figure")
    if args.animate:
        check_file(args.animate, (".gif", ".mp4"), "animation")
    if args.agents != 2 or args.group is not None:
        from .group_cmds import cmd_simulate_group
        return cmd_simulate_group(args, ge, go)
    fd, scene = _sim_scene(args)
    ego, opp = planning.agents(scene, ge, go)
    cal = online.loop_calibration(args.calibration, fd, scene.pair.frame,
                                  scene.pair.case_id, args.checkpoint)
    heuristic = online.calibrated(adapters.loop_heuristic(
        args.heuristic, fd, scene, args.checkpoint, args.traffic, args.duration), cal)
    traffic = planning.loop_traffic(args.traffic, fd, scene, args.duration, FRAME_DT,
                                    args.checkpoint, calibration=cal)
    t0 = time.perf_counter()
    cfg = planning.planner_config((scene.ego, scene.opponent),
                                  lateral_accel_mps2=args.lateral_accel)
    sim = _sim_config(args)
    res = simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), cfg, sim, heuristic,
                   args.seed, traffic, law=loop_law(sim.inference, args.law_checkpoint),
                   **planning.driver_args(scene, sim.opponent_driver))
    wall = time.perf_counter() - t0
    _loop_figures(args, res, ((ego.length, ego.width), (opp.length, opp.width)),
                  fd.road_map)
    doc = _loop_doc(args, res, scene, (ego, opp), cfg, sim, wall=wall, traffic=traffic,
                    cal=cal)
    if args.json:
        print(json.dumps(doc))
    else:
        _print_loop(doc, args.heuristic)
    return 0


def _sim_config(args):
    """The loop's :class:`planner.loop.SimConfig` from the flags (the log driver takes
    no oracle and no noisy view: one line, exit 2)."""
    from planner.loop.closed_loop import SimConfig
    belief = belief_of(args)
    if args.opponent_driver != "ph-mcts" and (belief["belief"] == "oracle"
                                              or args.heuristic == "noisy-gt"):
        raise DataError(f"--opponent-driver {args.opponent_driver} takes --belief infer or "
                        "fixed (its gamma has no truth) and --heuristic learned or none (no "
                        "plan to view noisily)")
    return SimConfig(duration_s=args.duration, iterations=args.iterations,
                     inference=inference_config(args), opponent_driver=args.opponent_driver,
                     jerk_limit=args.jerk_limit, **belief)


def _loop_doc(args, res, scene, agents, cfg, sim, *, wall: float, traffic, cal) -> dict:
    """``simulate --json`` of a pair's loop (see docs/cli.md)."""
    from planner.loop.closed_loop import loop_joint
    from planner.loop.outcomes import pair_outcome

    from ..wiring import online, planning
    from .loop_report import loop_summary
    doc = {"gamma_ego": agents[0].gamma, "gamma_opponent": agents[1].gamma,
           "collision": res.collision,
           "min_distance_m": round(res.min_distance_m, 3), "first_through": res.first_through,
           "stop_violations": res.stop_violations, "tail_steps": cfg.reward.tail_steps,
           "max_lateral_accel_mps2": round(res.max_lateral_accel(
               (scene.ego.path, scene.opponent.path)), 3),
           "gamma_estimate": [[round(float(t), 2), round(float(g), 4)]
                              for t, g in zip(res.t, res.gamma_estimate)],
           "converged_at_s": res.converged_at_s(), "steps": int(len(res.t) - 1),
           "joint": loop_joint(res, cfg, sim),
           **loop_summary(args, wall, res.timing_summary(), traffic, res.traffic_outcome,
                          contacts=True), "calibration": online.summary(cal),
           "belief": sim.belief, "held_gamma": sim.held_gamma,
           "jerk_limit": sim.jerk_limit,
           **pair_outcome(res, agents, cfg, sim.sim_dt), "opponent_driver": sim.opponent_driver}
    if sim.opponent_driver != "ph-mcts":  # no reward at a gamma it has not
        doc["gamma_opponent"] = doc["opponent_realised_reward"] = None
    if sim.opponent_driver == "log":  # the replaced human
        doc["replaced"] = planning.replaced_outcome(scene, doc["steps"], agents, cfg,
                                                    sim.sim_dt)
    return doc


def _loop_figures(args, res, sizes, road_map) -> None:
    """``--plot`` and ``--animate`` of a two-agent loop."""
    if args.plot:
        from data.plotting import save
        from planner.viz.sim_plot import plot_closed_loop
        save(plot_closed_loop(res, sizes, road_map).axes[0], args.plot)
    if args.animate:
        from planner.viz.sim_plot import animate
        animate(res, sizes, args.animate, road_map)


def _print_loop(doc: dict, heuristic: str) -> None:
    from .loop_report import print_outcome, print_traffic, seconds
    print(f"gamma ego {doc['gamma_ego']}, opponent {doc['gamma_opponent']} ({heuristic} "
          f"heuristic), {doc['steps']} steps in {doc['wall_time_s']:.1f} s: "
          f"{'COLLISION' if doc['collision'] else 'no collision'}, min distance "
          f"{doc['min_distance_m']:.2f} m, first through: {doc['first_through']}, "
          f"{doc['stop_violations']} stop lines passed without stopping; gamma "
          f"estimate {doc['gamma_estimate'][-1][1]:.2f} (within 0.1 of the truth from "
          f"{seconds(doc['converged_at_s'])})")
    print_traffic(doc)
    print_outcome(doc)
    tm = doc["timing"]
    if tm["ego_step_ms"] is not None:
        print("step time (median / p99): " + ", ".join(
            f"{k.removesuffix('_ms').replace('_', ' ')} {v['median']:.0f} / {v['p99']:.0f} ms"
            for k, v in tm.items()))
    j = doc["joint"]
    if j["inferred"] is not None:
        print(f"joint prediction in the loop: inferred ADE {j['inferred']['ADE']:.3f} m, "
              f"the heuristic's {j['prediction']['ADE']:.3f} m")


def joint_errors(fd, scene, heuristic: str, seed: int, pair_index: int, iterations: int,
                 checkpoint=None) -> dict:
    """ADE/FDE over the planning horizon of the inferred opponent trajectory and of the
    heuristic's most probable mode, both against the recorded positions."""
    from ..wiring import planning
    _, d = planning.plan_errors(fd, scene, heuristic, iterations, seed, pair_index,
                                checkpoint=checkpoint)
    return {k: (float(v.mean()), float(v[-1])) for k, v in d.items()}


def cmd_evaluate_joint(args) -> int:
    if args.protocol == "multi-agent":
        from .joint_cmds import cmd_multi_agent
        return cmd_multi_agent(args)
    given = [f for f, v in (("--per-case", args.per_case), ("--joint-checkpoint",
             args.joint_checkpoint), ("--game-checkpoint", args.game_checkpoint)) if v]
    if given:
        raise DataError(f"{given[0]} is for --protocol multi-agent")
    if args.plot:
        check_file(args.plot, what="figure")
    pairs = _joint_pairs(args)
    if args.plot and not args.plot_pair < len(pairs):
        raise DataError(f"--plot-pair {args.plot_pair}: only {len(pairs)} pairs evaluated")
    t0 = time.perf_counter()
    rows, joint = _evaluate_pairs(args, pairs)
    arr = {k: np.array([r[k] for r in rows]) for k in ("inferred", "prediction")}
    doc = {"pairs": len(rows), "heuristic": args.heuristic, "seed": args.seed,
           "inferred": {"ADE": round(float(arr["inferred"][:, 0].mean()), 4),
                        "FDE": round(float(arr["inferred"][:, 1].mean()), 4)},
           "prediction": {"ADE": round(float(arr["prediction"][:, 0].mean()), 4),
                          "FDE": round(float(arr["prediction"][:, 1].mean()), 4)},
           "inferred_better_ade_share": round(float(np.mean(arr["inferred"][:, 0]
                                                            < arr["prediction"][:, 0])), 4),
           "joint": _joint_doc(joint),
           "wall_time_s": round(time.perf_counter() - t0, 2)}
    if args.json:
        print(json.dumps(doc))
        return 0
    print(f"{doc['pairs']} pairs, {args.heuristic} heuristic: inferred ADE "
          f"{doc['inferred']['ADE']:.3f} FDE {doc['inferred']['FDE']:.3f}; prediction ADE "
          f"{doc['prediction']['ADE']:.3f} FDE {doc['prediction']['FDE']:.3f}; inferred better "
          f"on {100 * doc['inferred_better_ade_share']:.0f}% of pairs")
    _print_joint(doc["joint"])
    return 0


def _joint_pairs(args) -> list[dict]:
    """The pairs ``evaluate-joint`` scores: every pair of ``--kinds`` of ``--files`` (up to
    ``--pairs``), else ``--pairs`` validation pairs round-robin over the files."""
    from data.dataset import Dataset

    from ..wiring import sources
    from ..wiring.pairs import select_pairs
    ds = Dataset.open(args.data_root)
    ds.check_scenario(args.scenario)
    mining = sources.mining_of(args.kinds)
    if not args.files:
        return select_pairs(args.data_root, args.scenario, "val", args.pairs, mining=mining)
    pairs = []
    for f in ds.chosen_files(args.scenario, args.files):
        fd = sources.load_file(args.data_root, args.scenario, f)
        pairs += [p.to_json() | {"scenario": args.scenario, "case_id": p.case_id}
                  for p in sources.mined(fd, mining)]
    if not pairs:
        raise DataError(f"no pairs in files {args.files} of {args.scenario}")
    return pairs[:args.pairs]


def _evaluate_pairs(args, pairs: list[dict]) -> tuple[list, list]:
    """Per pair, the single inferred trajectory's errors and the joint metrics (and the
    ``--plot`` of pair ``--plot-pair``)."""
    import sys

    from tqdm import tqdm

    from data.scene import build_scene

    from ..wiring import sources
    from ..wiring.pairs import pair_from_json
    rows, joint = [], []
    for i, pj in enumerate(tqdm(pairs, desc="pairs", unit="pair", disable=None,
                                file=sys.stderr)):
        pair = pair_from_json(pj)
        fd = sources.load_file(args.data_root, args.scenario, pair.file)
        scene = build_scene(fd.tracks, pair, fd.road_map)
        rows.append(joint_errors(fd, scene, args.heuristic, args.seed, i, args.iterations,
                                 args.checkpoint))
        noisy = (np.random.default_rng([args.seed, i, 28]) if args.heuristic == "noisy-gt"
                 else None)
        joint.append(_joint_row(fd, scene, args.checkpoint, noisy))
        if args.plot and i == args.plot_pair:
            _plot_joint(args.plot, fd, scene, args.checkpoint)
    return rows, joint


def _plot_joint(path: str, fd, scene, checkpoint) -> None:
    """The pair's six most probable joint modes of the product of marginals beside the
    game's joint modes, over the recorded futures."""
    from data.plotting import save
    from planner.viz.joint_plot import plot_joint_modes

    from ..wiring import joint_eval as je
    w = je.pair_window(fd, scene, checkpoint)
    if w is None:
        raise DataError("--plot-pair: a driver's recording ends before the predictor's "
                        "horizon")
    gammas = je.courtesies(fd, scene, checkpoint)
    fig = plot_joint_modes(
        [("product of marginals: its six most probable joint modes",
          je.joint_of(w, "marginal").top(6)),
         (f"the game's joint modes (gamma {gammas[0]:.2f} / {gammas[1]:.2f})",
          je.joint_of(w, "game", gammas))], w.gt, w.now.start, fd.road_map)
    save(fig.axes[0], path)


def _joint_row(fd, scene, checkpoint, noisy_rng=None) -> dict | None:
    """One pair's joint metrics, marginal and game (None: a recording ends early), and
    the wall milliseconds of the game's joint prediction (both drivers' predictions at
    the three frames, the courtesy posterior, the game's law and its six modes). With
    ``noisy_rng`` (``--heuristic noisy-gt``) the marginals are the noisy ground truth
    and both courtesies 0.5 (a past window's noisy truth would reach past the start
    frame)."""
    from ..wiring import joint_eval as je
    t0 = time.perf_counter()
    w = je.pair_window(fd, scene, checkpoint, noisy_rng)
    if w is None:
        return None
    gammas = (0.5, 0.5) if noisy_rng is not None else je.courtesies(fd, scene, checkpoint)
    game = je.joint_of(w, "game", gammas)
    ms = (time.perf_counter() - t0) * 1000
    return {m: je.scores(w, game if m == "game" else je.joint_of(w, m, gammas))
            for m in je.METHODS} | {"gammas": [round(g, 4) for g in gammas], "ms": ms}


def _joint_doc(rows: list) -> dict:
    """``{"windows", "gammas" (per window, the drivers' inferred courtesies),
    "game_ms_per_pair" ({"median", "p90"}: the game's joint prediction), "marginal"
    | "game" | "game_gamma05" | "cover_only": {metric: {"mean", "ci95", "n"}},
    "game_minus_marginal" | "game_minus_game_gamma05" | "game_minus_cover_only": {metric:
    {...}}}``: means over the pairs with 95% intervals, and the paired differences."""
    from ..experiments.common import mean_ci
    from ..wiring.joint_eval import METHODS
    rows = [r for r in rows if r is not None]
    keys = list(rows[0]["marginal"]) if rows else []
    ms = np.array([r["ms"] for r in rows])
    doc = {"windows": len(rows), "gammas": [r["gammas"] for r in rows],
           "game_ms_per_pair": {"median": round(float(np.median(ms)), 1),
                                "p90": round(float(np.percentile(ms, 90)), 1)}
           if len(ms) else None}
    for m in METHODS:
        doc[m] = {k: mean_ci([r[m][k] for r in rows]) for k in keys}
    for name, a, b in (("game_minus_marginal", "game", "marginal"),
                       ("game_minus_game_gamma05", "game", "game_gamma05"),
                       ("game_minus_cover_only", "game", "cover_only")):
        doc[name] = {k: mean_ci([r[a][k] - r[b][k] for r in rows]) for k in keys}
    return doc


def _print_joint(j: dict) -> None:
    if not j["windows"]:
        return
    print(f"joint prediction, {j['windows']} windows (mean, 95% interval; the game's "
          f"{j['game_ms_per_pair']['median']:.0f} ms a pair, median):")
    for k, d in j["game_minus_marginal"].items():
        print(f"  {k}: marginal {j['marginal'][k]['mean']:.3f}, game "
              f"{j['game'][k]['mean']:.3f} (difference {d['mean']:+.3f} +- {d['ci95']:.3f})")
