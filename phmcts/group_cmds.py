"""``phmcts plan --agents 3 --group I``: the game of a mined group of three."""

from __future__ import annotations

import json

import numpy as np

from data.errors import DataError
from data.outputs import check_file

GROUP_METHODS = ("ph-mcts", "mcts", "ibr")


def _group_source(args):
    from . import group_planning, sources
    if args.data_root is None or not args.scenario:
        raise DataError("a group game needs --data-root and --scenario (real groups)")
    if any(v is not None for v in (args.pair, args.ego, args.opponent, args.frame)):
        raise DataError("--group takes no --pair, --ego, --opponent or --frame")
    fd = sources.load_file(args.data_root, args.scenario, args.file)
    return fd, group_planning.group_scene_of(fd, args.group or 0)


def cmd_plan_group(args) -> int:
    from planner.config import PlannerConfig
    from planner.group_game import group_arrays
    from planner.group_plan import action_indices, follower_value, plan_group

    from . import group_planning
    if args.agents not in (2, 3):
        raise DataError(f"--agents must be 2 or 3 for a group, got {args.agents}")
    if args.method not in GROUP_METHODS:
        raise DataError(f"--method {args.method} is not for groups (choose from "
                        f"{', '.join(GROUP_METHODS)})")
    if args.plot:
        check_file(args.plot, what="figure")
    fd, gs = _group_source(args)
    m = args.agents
    cfg = PlannerConfig(range_space=args.range_space)
    gammas = [args.gamma_ego] + [args.gamma_opponent] * (m - 1)
    agents = group_planning.group_agents(gs, gammas, m)
    heuristic = args.heuristic if args.method == "ph-mcts" else "none"
    ranges = group_planning.group_ranges(heuristic, fd, gs, agents, cfg,
                                         np.random.default_rng(args.seed), args.checkpoint)
    obstacles = group_planning.group_traffic(args.traffic, fd, gs, m, args.checkpoint)
    t_root = gs.group.frame * gs.dt
    plan_group(agents, cfg, args.method, ranges, heuristic, 10, args.seed, obstacles, t_root)
    res = plan_group(agents, cfg, args.method, ranges, heuristic, args.iterations, args.seed,
                     obstacles, t_root)
    value = follower_value(group_arrays(agents, cfg, obstacles, t_root), cfg,
                           action_indices(cfg, res.actions))
    ids = [a.track.track_id for a in gs.agents[:m]]
    if args.plot:
        from data.plotting import save
        from planner.plot import plot_group_plan
        save(plot_group_plan(gs, res, obstacles), args.plot)
    if args.json:
        print(json.dumps({"agents": ids, "frame": gs.group.frame} | res.to_json()
                         | value.to_json()))
        return 0
    print(f"{res.method} ({res.heuristic}) on group {' > '.join(map(str, ids))} at frame "
          f"{gs.group.frame}, {res.iterations} iterations in {res.wall_time_s * 1000:.1f} ms: "
          f"{'safe' if res.safe else 'UNSAFE (braking fallback)'}, max depth {res.max_depth} "
          f"of {m * cfg.horizon}, {res.nodes} nodes")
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
    return 0
