"""The contested pairs and the one closed loop that every experiment runs.

:func:`contested_pairs` picks pairs by their *contested start*
(:func:`data.contest.contested_start`, read from the start state only, never an
outcome); :func:`run_loop` runs one job's closed loop (:func:`planner.loop.simulate`)
with the experiments' seed rule ``seed * 10007 + pair index``; :func:`loop_budget` and
:func:`parse_presets` read the arguments the closed-loop experiments share.
"""

from __future__ import annotations

from typing import NamedTuple

from data.contest import ContestConfig, contested_start
from data.errors import DataError
from data.scene import speed_limit_mps

from .vocabulary import PRESETS
from .pairs import scene_for, select_pairs


EXPECTED = {"courteous-ego": "opponent", "courteous-opponent": "ego", "both-egoistic": "ego"}
"""Who passes first in the paper's three settings."""
assert set(EXPECTED) == set(PRESETS)


def step_times(res) -> dict:
    """The loop's step timings (medians, and the ego's p99) in ms, for run.json."""
    t = res.timing_summary()
    return {"ego_step_ms_median": t["ego_step_ms"]["median"],
            "ego_step_ms_p99": t["ego_step_ms"]["p99"],
            "opponent_step_ms_median": t["opponent_step_ms"]["median"],
            "inference_ms_median": t["inference_ms"]["median"]}


def add_loop_args(p) -> None:
    """``--heuristic``, ``--iterations``, ``--duration`` and ``--max-gap``: the closed-loop
    experiments' loops."""
    from .vocabulary import GUIDING, budget
    p.add_argument("--heuristic", choices=GUIDING, default="learned")
    p.add_argument("--iterations", type=budget, default=30000, help="per plan")
    p.add_argument("--duration", type=float, default=8.0, metavar="S")
    add_contest_args(p)


def add_contest_args(p, what: str = "contested pairs only") -> None:
    """``--max-gap`` of :func:`contested_pairs` (every experiment that uses them)."""
    p.add_argument("--max-gap", type=float, default=ContestConfig.max_gap_s, metavar="S",
                   help=f"{what}: free-drive arrival gap at most S")


def parse_presets(text: str) -> list[str]:
    """A comma list of :data:`~planner.game.PRESETS` names."""
    presets = [t.strip() for t in text.split(",") if t.strip()]
    if not presets or any(p not in PRESETS for p in presets):
        raise DataError(f"bad --presets {text!r}: choose from {', '.join(PRESETS)}")
    return presets


def contested_pairs(args, strict: bool = True) -> list[dict]:
    """``args.pairs`` pairs of ``args.split`` with a contested start (free-drive gap at
    most ``args.max_gap``), each re-timed to that start (``strict`` off: up to that
    many, at least one)."""
    if not args.max_gap > 0:
        raise DataError("--max-gap must be > 0")
    contest = ContestConfig(max_gap_s=args.max_gap)
    return select_pairs(
        args.data_root, args.scenario, args.split, args.pairs,
        pick=lambda p, fd, prepared: contested_start(
            p, fd.tracks, speed_limit_mps(fd.road_map), contest, prepared=prepared,
            road_map=fd.road_map),
        what=f"contested pairs (free-drive gap <= {args.max_gap} s)", strict=strict)


def loop_budget(args, quick_pairs: int, quick_s: float) -> tuple[list[str], float, int]:
    """``(presets, duration, iterations)`` of a closed-loop experiment's arguments;
    ``--quick`` caps the pairs at ``quick_pairs``, the seeds at 1, the loops at
    ``quick_s`` seconds and the plans at 2,000 iterations."""
    presets = parse_presets(args.presets)
    if not 0 < args.duration <= 60:
        raise DataError("--duration must be in (0, 60] s")
    duration, its = args.duration, args.iterations
    if args.quick:
        args.pairs, args.seeds = min(args.pairs, quick_pairs), 1
        duration, its = min(duration, quick_s), min(its, 2000)
    return presets, duration, its


class LoopRun(NamedTuple):
    """One job's closed loop: the result, its scene and file, the two agents (true
    gammas), the heuristic and the loop's wall time."""

    res: object
    fd: object
    scene: object
    agents: tuple
    heuristic: object
    wall_s: float
    traffic: object = None  # the loop's planner.loop.LoopTraffic
    calibration: object = None  # its phmcts.wiring.online.LoopCalibration (None: offline)
    cfg: object = None  # the loop's planner.game.config.PlannerConfig


class LoopSetup(NamedTuple):
    """Everything a job's closed loop starts from (:func:`loop_setup`)."""

    fd: object
    scene: object
    agents: tuple
    heuristic: object
    traffic: object
    calibration: object
    cfg: object
    replay: object
    idm: object
    seed: int


def loop_setup(job: dict, sim, heuristic: str) -> LoopSetup:
    """A job's loop before it runs (see :func:`run_loop`; the Gymnasium environment
    starts its episodes here too): its scene, agents at their true gammas, heuristic,
    traffic, calibration, planner configuration, opponent driver and seed."""
    import torch

    from . import adapters, online, planning
    torch.set_num_threads(1)
    fd, scene = scene_for(job)
    if job.get("role", "leader") == "follower":  # the ego takes the follower's place
        from data.scene import build_scene
        scene = build_scene(fd.tracks, scene.pair.swapped(), fd.road_map)
    gammas = (PRESETS[job["preset"]] if "preset" in job
              else (job["gamma_ego"], job["gamma_opponent"]))
    ego, opp = planning.agents(scene, *gammas)
    cal = online.loop_calibration(job.get("calibration", "banded"), fd, scene.pair.frame,
                                  scene.pair.case_id, job["checkpoint"])
    h = online.calibrated(adapters.loop_heuristic(
        heuristic, fd, scene, job["checkpoint"], job.get("traffic", "none"), sim.duration_s),
        cal)
    traffic = planning.loop_traffic(job.get("traffic", "none"), fd, scene, sim.duration_s,
                                    sim.sim_dt, job["checkpoint"], calibration=cal)
    cfg = planning.planner_config((scene.ego, scene.opponent))
    drive = planning.driver_args(scene, sim.opponent_driver)
    seed = job.get("loop_seed", job["seed"] * 10007 + job["pair_index"])
    return LoopSetup(fd, scene, (ego, opp), h, traffic, cal, cfg, drive["replay"],
                     drive["idm"], seed)


def run_loop(job: dict, sim, heuristic: str, observer=None, *, law=None,
             on_state=None) -> LoopRun:
    """The closed loop of a job (``pair``, ``role``: default leader, ``follower`` swaps the
    pair's roles; ``preset`` or ``gamma_ego`` and ``gamma_opponent``, ``seed``,
    ``pair_index``, ``data_root``, ``checkpoint``, ``traffic``: default none,
    ``calibration``: default banded) as this experiment runs it, with the loop's seed
    ``seed * 10007 + pair index`` (or ``loop_seed``); one torch thread; ``observer``,
    ``law``, ``on_state``: see :func:`planner.loop.simulate`; with ``sim.opponent_driver
    == "log"`` the opponent is its recording (:func:`phmcts.wiring.planning.replay_of`), with
    ``"idm"`` the IDM driver (:func:`phmcts.wiring.planning.idm_of`)."""
    import time

    from planner.loop.closed_loop import simulate
    u = loop_setup(job, sim, heuristic)
    ego, opp = u.agents
    t0 = time.perf_counter()
    res = simulate(ego, opp, (u.scene.ego.s_ip, u.scene.opponent.s_ip), u.cfg, sim,
                   u.heuristic, u.seed, u.traffic, observer=observer, law=law,
                   on_state=on_state, replay=u.replay, idm=u.idm)
    return LoopRun(res, u.fd, u.scene, u.agents, u.heuristic, time.perf_counter() - t0,
                   u.traffic, u.calibration, u.cfg)
