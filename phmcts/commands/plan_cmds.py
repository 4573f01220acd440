"""``phmcts plan`` and ``phmcts bench``."""

from __future__ import annotations

import json
import time

import numpy as np

from data.constants import FRAME_DT
from data.errors import DataError
from data.outputs import check_file

from ..wiring.vocabulary import (HEURISTICS, METHODS, RANGE_SPACES, add_lateral_accel_arg,
    add_traffic_arg, at_most, budget)


def add_plan(sub, positive_int, non_negative_int) -> None:
    p = sub.add_parser("plan", help="plan one scene with PH-MCTS, general MCTS or IBR")
    p.add_argument("--data-root", metavar="DIR", help="INTERACTION folder (default: synthetic)")
    p.add_argument("--scenario", metavar="NAME")
    p.add_argument("--file", type=non_negative_int, default=0, metavar="F")
    p.add_argument("--pair", type=non_negative_int, default=None, metavar="I")
    p.add_argument("--ego", type=non_negative_int, metavar="ID")
    p.add_argument("--opponent", type=non_negative_int, metavar="ID")
    p.add_argument("--frame", type=non_negative_int, metavar="FR")
    p.add_argument("--method", choices=METHODS, default="ph-mcts")
    p.add_argument("--heuristic", choices=HEURISTICS, default="noisy-gt")
    p.add_argument("--iterations", type=budget, default=30000)
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--gamma-ego", type=float, default=0.5)
    p.add_argument("--gamma-opponent", type=float, default=0.5)
    p.add_argument("--range-space", choices=RANGE_SPACES, default="sv")
    p.add_argument("--checkpoint", metavar="PATH",
                   help="predictor for --heuristic learned and --traffic predicted")
    add_traffic_arg(p)
    add_lateral_accel_arg(p)
    p.add_argument("--agents", type=int, default=2, metavar="M",
                   help="2: the pair's game; 3: the game of a mined group of three "
                        "(with --group; methods ph-mcts, mcts, ibr)")
    p.add_argument("--group", type=non_negative_int, default=None, metavar="I",
                   help="index into the file's mined groups (see `phmcts scenes --agents 3`)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="PNG")
    p.set_defaults(run=cmd_plan)


def add_bench(sub, positive_int) -> None:
    p = sub.add_parser("bench", help="planner speed on a fixed synthetic scene (K = 6)")
    p.add_argument("--iterations", type=budget, default=30000)
    p.add_argument("--repeats", type=positive_int, default=20)
    p.add_argument("--traffic", type=int, default=0, metavar="V",
                   help="also time the scene amid V recorded traffic vehicles (0 to 50; "
                        "the synthetic pair's time-shifted copies) and report the ratio")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_bench)


def _scene(args):
    from data.mining import pair_for
    from data.scene import build_scene

    from ..wiring import sources
    if args.data_root is None:
        fd = sources.synthetic_file(0)
    elif not args.scenario:
        raise DataError("--scenario is required with --data-root")
    else:
        fd = sources.load_file(args.data_root, args.scenario, args.file)
    ids = (args.ego, args.opponent, args.frame)
    if any(v is not None for v in ids):
        if None in ids or args.pair is not None:
            raise DataError("give --pair I, or all of --ego ID --opponent ID --frame FR")
        pair = pair_for(fd.tracks, args.ego, args.opponent, args.frame, fd.file, fd.road_map)
        return fd, build_scene(fd.tracks, pair, fd.road_map)
    return fd, sources.scene_of(fd, args.pair or 0)


def _check_gamma(*values) -> None:
    for g in values:
        if not (np.isfinite(g) and 0 <= g <= 1):
            raise DataError(f"gamma must be in [0, 1], got {g}")


def cmd_plan(args) -> int:
    from ..wiring import planning
    _check_gamma(args.gamma_ego, args.gamma_opponent)
    if args.agents != 2 or args.group is not None:
        from .group_cmds import cmd_plan_group
        return cmd_plan_group(args)
    if args.plot:
        check_file(args.plot, what="figure")
        if args.method not in ("ph-mcts", "mcts"):
            raise DataError("--plot shows a joint tree: use --method ph-mcts or mcts")
    fd, scene = _scene(args)
    cfg = planning.planner_config((scene.ego, scene.opponent), range_space=args.range_space,
                                  lateral_accel_mps2=args.lateral_accel)
    heuristic = "none" if args.method != "ph-mcts" else args.heuristic
    obstacles = planning.traffic_obstacles(args.traffic, fd, scene, checkpoint=args.checkpoint)

    def run(iterations):
        return planning.plan_scene(fd, scene, cfg, args.method, heuristic, iterations,
                                   args.seed, np.random.default_rng(args.seed),
                                   gammas=(args.gamma_ego, args.gamma_opponent),
                                   checkpoint=args.checkpoint, keep_tree=True, obstacles=obstacles)
    run(10)  # loads the compiled search, so the reported time is the search's
    res, _, ranges = run(args.iterations)
    if args.plot:  # a joint tree (checked before the work)
        from data.plotting import save
        from planner.viz.plot import plot_search
        save(plot_search(res.tree, res, ranges, cfg, scene=scene, obstacles=obstacles)
             .axes[0], args.plot)
    value = planning.game_value(res, scene, cfg, (args.gamma_ego, args.gamma_opponent),
                                obstacles)
    coupled = planning.scene_coupling(scene, cfg)
    if args.json:
        print(json.dumps(res.to_json() | value.to_json() | coupled.to_json()))
    else:
        _print_plan(res, value, coupled, scene, args.traffic)
    return 0


def _print_plan(res, value, coupled, scene, traffic: str) -> None:
    print(f"{res.method} ({res.heuristic}) on pair {scene.pair.ego_id} vs "
          f"{scene.pair.opponent_id} at frame {scene.pair.frame}, {res.iterations} iterations "
          f"in {res.wall_time_s * 1000:.1f} ms"
          + (f", {res.rounds} rounds, {'converged' if res.converged else 'not converged'}"
             if res.converged is not None else ""))
    print(f"ego actions {list(res.ego_actions)}  opponent actions {list(res.opponent_actions)}")
    print(f"traffic ({traffic}): {res.traffic} vehicles checked, {res.traffic_near} "
          "within reach of the plan")
    same = (" (equal: at gamma 0.5 each, both rewards are the mean of the two egoisms)"
            if res.ego_reward == res.opponent_reward else "")
    print(f"ego R {res.ego_reward:.3f}  opponent R {res.opponent_reward:.3f}{same}  "
          f"{'safe' if res.safe else 'UNSAFE (braking fallback)'}  max depth {res.max_depth}  "
          f"nodes {res.nodes}")
    print(f"against the opponent's best response {list(value.opponent_actions)}: ego R "
          f"{value.ego_value:.3f} (the plan's value in the game: the ego's actions "
          f"against the opponent's exact best response to them; R above replays the joint "
          f"plan the tree extracted, the tree's own opponent actions, so either can be "
          f"higher), opponent R {value.opponent_value:.3f}")
    gain = coupled.interaction_gain
    print("interaction gain (solo optima minus the joint optimum, raw egoism): "
          + ("none (no safe joint plan)" if gain is None else f"{gain:.3f}"))
    if res.visits_by_layer:
        print("V_max/V_other by layer: " + "  ".join(f"{a}/{b}" for a, b in res.visits_by_layer))


def bench_problem(traffic: int = 0):
    """The fixed benchmark: synthetic scene seed 0 (pair 1 vs 2), noisy-GT prediction
    (K = 6, seed 0); with ``traffic`` vehicles also their recorded futures (the log)."""
    from data.synthetic import SyntheticConfig, generate
    from data.scene import build_scene
    from planner.game.config import PlannerConfig

    from ..wiring import planning, sources
    gen = generate(np.random.default_rng(0), SyntheticConfig(traffic=traffic))
    fd = sources.FileData("synthetic", 0, gen.tracks(), gen.road_map)
    pair = next(p for p in sources.mined(fd) if {p.ego_id, p.opponent_id} == {1, 2})
    scene = build_scene(fd.tracks, pair, fd.road_map)
    cfg = PlannerConfig()
    ego, opp = planning.agents(scene, 0.5, 0.5)
    ranges = planning.ranges_for(planning.noisy_gt(scene, np.random.default_rng(0)), opp, cfg)
    return ego, opp, cfg, ranges, planning.traffic_obstacles("log", fd, scene), pair.frame * FRAME_DT


def _timed(runs, repeats: int) -> list[np.ndarray]:
    """Wall times ``[repeats]`` of each of ``runs`` (called with the repeat's seed),
    interleaved so that a change in the machine's load hits all of them alike."""
    times = [[] for _ in runs]
    for r in range(repeats):
        for run, out in zip(runs, times):
            t0 = time.perf_counter()
            run(r)
            out.append(time.perf_counter() - t0)
    return [np.asarray(t) for t in times]


def _bench_plans(iterations: int, traffic: int):
    """``(two(seed), amid(seed))``: the fixed problem's plan alone and amid ``traffic``
    recorded vehicles, each compiled (or loaded from the cache) by a first call."""
    from planner.search.plan import plan
    ego, opp, cfg, ranges, obstacles, t_root = bench_problem(traffic)

    def two(r):
        return plan([ego, opp], cfg, "ph-mcts", ranges, "noisy-gt", iterations, r)

    def amid(r):
        return plan([ego, opp], cfg, "ph-mcts", ranges, "noisy-gt", iterations, r,
                    obstacles=obstacles, t_root=t_root)
    two(0), amid(0)
    return two, amid


def bench_iterations_per_s(iterations: int = 30000, repeats: int = 5) -> float:
    """``phmcts bench``'s figure (its fixed problem, no traffic), measured here."""
    t = _timed([_bench_plans(iterations, 0)[0]], repeats)[0]
    return round(float(iterations / np.median(t)), 1)


def cmd_bench(args) -> int:
    if not 0 <= args.traffic <= 50:
        raise DataError(f"--traffic takes 0 to 50 vehicles, got {args.traffic}")
    two, amid = _bench_plans(args.iterations, args.traffic)
    t, tt = _timed([two, amid] if args.traffic else [two], args.repeats) + [None] * (
        not args.traffic)
    doc = {"iterations": args.iterations, "repeats": args.repeats,
           "iterations_per_s": round(float(args.iterations / np.median(t)), 1),
           "plan_ms_median": round(float(np.median(t) * 1000), 3),
           "plan_ms_p99": round(float(np.percentile(t, 99) * 1000), 3)}
    if args.traffic:
        res = amid(0)
        doc["traffic"] = {"vehicles": res.traffic, "near": res.traffic_near,
                          "iterations_per_s": round(float(args.iterations / np.median(tt)), 1),
                          "ratio": round(float(np.median(t) / np.median(tt)), 3)}
    if args.json:
        from ..wiring.provenance import environment
        print(json.dumps(doc | {"environment": environment()}))
        return 0
    print(f"{doc['iterations_per_s']:.0f} iterations/s; a {args.iterations}-iteration plan "
          f"takes {doc['plan_ms_median']:.1f} ms (median), {doc['plan_ms_p99']:.1f} ms "
          f"(p99) over {args.repeats} repeats")
    if args.traffic:
        tr = doc["traffic"]
        print(f"amid {tr['vehicles']} traffic vehicles ({tr['near']} within reach): "
              f"{tr['iterations_per_s']:.0f} iterations/s, {tr['ratio']:.0%} of the "
              "two-vehicle speed")
    return 0


def add_bench_predictor(sub, positive_int) -> None:
    p = sub.add_parser("bench-predictor", help="predictor latency: one agent, and a batch")
    p.add_argument("--checkpoint", metavar="PATH")
    p.add_argument("--repeats", type=positive_int, default=50)
    p.add_argument("--batch", type=at_most(4_096, "windows in one batch: 1.2 GB"), default=256)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_bench_predictor)


def cmd_bench_predictor(args) -> int:
    """Times ``EnsemblePredictor.predict`` (features given) on the synthetic scene."""
    import torch

    from models.features import windows
    from models.predictor import EnsemblePredictor

    from ..wiring import sources
    from ..wiring.adapters import DEFAULT_CHECKPOINT
    fd = sources.synthetic_file(0)
    pred = EnsemblePredictor.load(args.checkpoint or DEFAULT_CHECKPOINT, fd.road_map)
    s = windows(fd.tracks, pred.bank, pred.cfg.features, 1)
    one = {k: v[:1] for k, v in s.items()}
    idx = np.arange(args.batch) % len(s["origin"])
    batch = {k: v[idx] for k, v in s.items()}
    torch.set_num_threads(1)

    def timed(sample, n):
        pred.predict(sample, sample["track_id"], sample["frame"] * FRAME_DT)
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            pred.predict(sample, sample["track_id"], sample["frame"] * FRAME_DT)
            out.append(time.perf_counter() - t0)
        return np.asarray(out) * 1000
    t1, tb = timed(one, args.repeats), timed(batch, max(3, args.repeats // 10))
    doc = {"members": len(pred.nets), "threads": 1, "one_agent_ms_median": round(float(
        np.median(t1)), 3), "one_agent_ms_p99": round(float(np.percentile(t1, 99)), 3),
        "batch": args.batch, "batch_ms_median": round(float(np.median(tb)), 3)}
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"{doc['members']} members, 1 thread: one agent {doc['one_agent_ms_median']:.1f} ms"
              f" (p99 {doc['one_agent_ms_p99']:.1f}); {args.batch} agents "
              f"{doc['batch_ms_median']:.1f} ms")
    return 0
