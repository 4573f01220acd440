"""``phmcts bench-env``: the Gymnasium environment's speed, per driver (issue 46).

Each driver of ``--opponents`` runs ``--episodes`` episodes of ``--duration`` s on the
scenario's first contested pairs with the recorded traffic replayed, the controlled car
holding 0.5 m/s^2 (a policy that costs nothing) and no predictor in the observation;
measured: environment steps a second over the calls of ``step`` (the episode's end,
whose outcome is computed then, included; ``reset`` not), the episode's wall time, and
the environment's own time a step beyond the other driver's (the loop's
``opponent_step_ms``: its plan, its rule or its recording). Beside them the planner's
iterations a second on ``phmcts bench``'s fixed problem, measured in the same process,
so that a PH-MCTS episode's time can be scaled to another machine. The command line
imports gymnasium only when this command runs.
"""

from __future__ import annotations

import json
import time

import numpy as np

from data.errors import DataError


def add_bench_env(sub, positive_int) -> None:
    from ..wiring.vocabulary import budget
    p = sub.add_parser("bench-env", help="the Gymnasium environment's speed, per driver")
    p.add_argument("--data-root", metavar="DIR",
                   help="INTERACTION folder (default: the synthetic roundabout)")
    p.add_argument("--scenario", metavar="NAME")
    p.add_argument("--opponents", default="idm,log,ph-mcts", metavar="LIST")
    p.add_argument("--episodes", type=positive_int, default=5)
    p.add_argument("--duration", type=float, default=8.0, metavar="S")
    p.add_argument("--iterations", type=budget, default=30000, help="the PH-MCTS driver's")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_bench_env)


def _driver(args, opponent: str) -> dict:
    from ..env import InteractionEnv
    env = InteractionEnv(data_root=args.data_root, scenario=args.scenario,
                         opponent=opponent, heuristic="learned" if opponent == "ph-mcts"
                         else "none", traffic="replay", traffic_view="log",
                         duration_s=args.duration, iterations=args.iterations,
                         pairs=args.episodes)
    steps, step_s, walls, own = 0, 0.0, [], []
    try:
        for ep in range(min(args.episodes, len(env.catalogue.pairs))):
            env.reset(seed=ep, options={"episode": ep})
            t_ep = time.perf_counter()
            while True:
                t0 = time.perf_counter()
                *_, term, trunc, _ = env.step(np.array([0.5], dtype=np.float32))
                step_s += time.perf_counter() - t0
                steps += 1
                if term or trunc:
                    break
            walls.append(time.perf_counter() - t_ep)
            timing = env._ep.loop.rec.timing
            n = len(timing["opponent_step_ms"])
            own.append((walls[-1] * 1000 - sum(timing["opponent_step_ms"])) / max(n, 1))
    finally:
        env.close()
    return {"episodes": len(walls), "steps": steps,
            "steps_per_s": round(steps / step_s, 1),
            "episode_wall_s_median": round(float(np.median(walls)), 3),
            "own_ms_per_step_median": round(float(np.median(own)), 3)}


def cmd_bench_env(args) -> int:
    from planner.game.config import DRIVERS

    from .plan_cmds import bench_iterations_per_s
    from ..wiring.vocabulary import choices
    names = choices(args.opponents, DRIVERS, "opponents")
    if not 0 < args.duration <= 60:
        raise DataError("--duration must be in (0, 60] s")
    doc = {"scenario": args.scenario or "SYN_Roundabout", "duration_s": args.duration,
           "drivers": {n: _driver(args, n) for n in names},
           "planner_iterations_per_s": bench_iterations_per_s()}
    if args.json:
        from ..wiring.provenance import environment
        print(json.dumps(doc | {"environment": environment()}))
        return 0
    for n, d in doc["drivers"].items():
        print(f"{n:8s} {d['steps_per_s']:8.0f} steps/s, a {args.duration:g} s episode in "
              f"{d['episode_wall_s_median']:.2f} s (median of {d['episodes']}), the "
              f"environment's own {d['own_ms_per_step_median']:.2f} ms a step")
    print(f"(the planner: {doc['planner_iterations_per_s']:,.0f} iterations/s on "
          "`phmcts bench`'s problem)")
    return 0
