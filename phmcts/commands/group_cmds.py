"""``phmcts plan --agents 3 --group I``: the game of a mined group of three."""

from __future__ import annotations

import json

import numpy as np

from data.errors import DataError
from data.outputs import check_file


def _group_source(args):
    from ..wiring import group_planning, sources
    if args.data_root is None or not args.scenario:
        raise DataError("a group game needs --data-root and --scenario (real groups)")
    if any(v is not None for v in (args.pair, args.ego, args.opponent, args.frame)):
        raise DataError("--group takes no --pair, --ego, --opponent or --frame")
    fd = sources.load_file(args.data_root, args.scenario, args.file)
    return fd, group_planning.group_scene_of(fd, args.group or 0)


def cmd_plan_group(args) -> int:
    from planner.game.config import GROUP_METHODS
    from planner.game.game import game_arrays
    from planner.search.plan import action_indices, plan
    from planner.values.group_value import follower_value

    from ..wiring import group_planning, planning
    _check_plan_group(args, GROUP_METHODS)
    fd, gs = _group_source(args)
    m = args.agents
    cfg = planning.planner_config(gs.agents[:m], range_space=args.range_space,
                                  lateral_accel_mps2=args.lateral_accel)
    gammas = [args.gamma_ego] + [args.gamma_opponent] * (m - 1)
    agents = group_planning.group_agents(gs, gammas, m)
    heuristic = args.heuristic if args.method == "ph-mcts" else "none"
    ranges = group_planning.group_ranges(heuristic, fd, gs, agents, cfg,
                                         np.random.default_rng(args.seed), args.checkpoint)
    obstacles = group_planning.group_traffic(args.traffic, fd, gs, m, args.checkpoint)
    t_root = gs.group.frame * gs.dt
    plan(agents, cfg, args.method, ranges, heuristic, 10, args.seed,
         obstacles=obstacles, t_root=t_root)  # load the compiled search
    res = plan(agents, cfg, args.method, ranges, heuristic, args.iterations, args.seed,
               obstacles=obstacles, t_root=t_root)
    value = follower_value(game_arrays(agents, cfg, obstacles, t_root), cfg,
                           action_indices(cfg, res.actions))
    ids = [a.track.track_id for a in gs.agents[:m]]
    if args.plot:
        from data.plotting import save
        from planner.viz.plot import plot_group_plan
        save(plot_group_plan(gs, res, obstacles), args.plot)
    if args.json:
        print(json.dumps({"agents": ids, "frame": gs.group.frame} | res.to_json()
                         | value.to_json()))
    else:
        _print_group_plan(args, res, value, ids, gs.group.frame, m * cfg.horizon)
    return 0


def _check_plan_group(args, methods) -> None:
    if args.agents not in (2, 3):
        raise DataError(f"--agents must be 2 or 3 for a group, got {args.agents}")
    if args.method not in methods:
        raise DataError(f"--method {args.method} is not for groups (choose from "
                        f"{', '.join(methods)})")
    if args.plot:
        check_file(args.plot, what="figure")


def _print_group_plan(args, res, value, ids, frame: int, layers: int) -> None:
    print(f"{res.method} ({res.heuristic}) on group {' > '.join(map(str, ids))} at frame "
          f"{frame}, {res.iterations} iterations in {res.wall_time_s * 1000:.1f} ms: "
          f"{'safe' if res.safe else 'UNSAFE (braking fallback)'}, max depth {res.max_depth} "
          f"of {layers}, {res.nodes} nodes")
    for vid, acts, r in zip(ids, res.actions, res.rewards):
        print(f"  #{vid}: actions {list(acts)}  R {r:.3f}")
    print(f"ego value against best-responding followers "
          f"({'exact' if value.exact else 'their iterated best response'}, "
          f"{value.rounds} rounds{'' if value.converged else ', not settled'}): "
          f"{value.ego_value:.3f}")
    print(f"traffic ({args.traffic}): {res.traffic} vehicles checked, "
          f"{len(res.near_ids)} within reach")
    if res.visits_by_layer:
        print("V_max/V_other by layer: " + "  ".join(f"{a}/{b}" for a, b in res.visits_by_layer))


def _group_predictions(args, fd, gs):
    """``(heuristic, traffic, calibration)`` of a group's loop: the learned heuristic (or
    the one asked for) and the traffic's view, both scaled by the loop's online
    calibration where ``--calibration online`` asks for one."""
    from data.constants import FRAME_DT
    from planner.loop.skeleton import LoopHeuristic

    from ..wiring import adapters, online, planning
    cal = online.loop_calibration(args.calibration, fd, gs.group.frame, gs.group.case_id,
                                  args.checkpoint)
    h = LoopHeuristic("learned", adapters.learned_group_heuristic(fd, gs, args.checkpoint)) \
        if args.heuristic == "learned" else LoopHeuristic(args.heuristic)
    traffic = planning.loop_traffic(args.traffic, fd, gs, args.duration, FRAME_DT,
                                    args.checkpoint, calibration=cal)
    return online.calibrated(h, cal), traffic, cal


def cmd_simulate_group(args, ge: float, go: float) -> int:
    """``simulate --agents 3 --group I``: the group's closed loop (every follower with
    courtesy ``go``)."""
    import time

    from planner.loop.closed_loop import SimConfig
    from planner.loop.group_loop import simulate_group
    from planner.loop.outcomes import agent_outcomes

    from ..wiring import group_planning, online, planning
    from .loop_report import loop_summary, print_traffic, seconds
    from ..wiring.vocabulary import belief_of, inference_config
    if args.agents != 3:
        raise DataError(f"--group needs --agents 3 (its whole group), got {args.agents}")
    if args.contested or args.synthetic:
        raise DataError("--agents 3 takes no --contested or --synthetic")
    args.pair = args.ego = args.opponent = args.frame = None
    fd, gs = _group_source(args)
    agents = group_planning.group_agents(gs, [ge, go, go], 3)
    h, traffic, cal = _group_predictions(args, fd, gs)
    belief = belief_of(args)
    args.law = "search"  # the learned law's features describe a pair's game, not a group's
    sim = SimConfig(duration_s=args.duration, iterations=args.iterations,
                    inference=inference_config(args), jerk_limit=args.jerk_limit, **belief)
    cfg = planning.planner_config(gs.agents, lateral_accel_mps2=args.lateral_accel)
    t0 = time.perf_counter()
    res = simulate_group(agents, [a.s_ip for a in gs.agents], cfg, sim, h, args.seed, traffic)
    wall = time.perf_counter() - t0
    ids = [a.track.track_id for a in gs.agents]
    _group_figures(args, res, [(a.length, a.width) for a in agents], ids, fd.road_map)
    doc = _group_loop_doc(res, ids, [a.path for a in agents]) | loop_summary(
        args, wall, res.timing_summary(), traffic, res.traffic_outcome) | {
        "calibration": online.summary(cal), "belief": belief["belief"],
        "held_gamma": belief["held_gamma"], "outcomes": {
            str(i): o for i, o in zip(ids, agent_outcomes(res, agents, cfg, sim.sim_dt))}}
    if args.json:
        print(json.dumps(doc))
        return 0
    print(f"group {' > '.join(map(str, ids))}, gammas {res.gammas} ({args.heuristic} "
          f"heuristic), {doc['steps']} steps in {wall:.1f} s: "
          f"{'COLLISION' if res.collision else 'no collision'}, min distance "
          f"{res.min_distance_m:.2f} m, order through the interaction points: "
          f"{' > '.join(map(str, doc['order'])) or 'none'}")
    for vid, est in doc["final_estimates"].items():
        print(f"  the ego's estimate of #{vid}: {est:.2f} (within 0.1 of the truth from "
              f"{seconds(doc['converged_at_s'][vid])})")
    print_traffic(doc)
    return 0


def _group_loop_doc(res, ids: list[int], paths) -> dict:
    """``simulate --agents 3 --json``'s fields of the loop itself (ids: the vehicles,
    paths: theirs)."""
    return {"agents": ids, "gammas": list(res.gammas), "collision": res.collision,
            "min_distance_m": round(res.min_distance_m, 3),
            "stop_violations": res.stop_violations,
            "max_lateral_accel_mps2": round(res.max_lateral_accel(paths), 3),
            "order": [ids[i] for i in res.order], "steps": int(len(res.t) - 1),
            "gamma_estimates": {str(ids[j]): [[round(float(t), 2), round(float(e), 4)]
                                              for t, e in zip(res.t, res.estimates[:, j - 1])]
                                for j in range(1, 3)},
            "final_estimates": {str(ids[j]): round(float(res.estimates[-1, j - 1]), 4)
                                for j in range(1, 3)},
            "converged_at_s": {str(ids[j]): res.converged_at_s(j=j) for j in range(1, 3)}}


def _group_figures(args, res, sizes, ids, road_map) -> None:
    """``--plot`` and ``--animate`` of a group loop."""
    if args.plot:
        from data.plotting import save
        from planner.viz.sim_plot import plot_group_loop
        save(plot_group_loop(res, sizes, [f"#{i}" for i in ids], road_map).axes[0],
             args.plot)
    if args.animate:
        from planner.viz.sim_plot import animate
        animate(res, sizes, args.animate, road_map)
