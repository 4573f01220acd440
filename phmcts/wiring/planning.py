"""Wiring scenes, heuristics and the planner (the composition root for planning).

Heuristics about the opponent, all as a :class:`data.prediction.Prediction` at the start
frame and then turned into the planner's confidence ranges:

* ``noisy-gt`` — the paper's: the recorded future (3 s, or what is recorded up to it)
  with N(0, 0.4^2) m noise per point, K = 6 samples, covariance 0.4^2 I;
* ``learned`` — the shipped predictor ensemble on the opponent's recorded 1 s history,
  its neighbours and the map;
* ``none`` — no heuristic (general MCTS).

Traffic (``--traffic``, :mod:`data.traffic`): ``predicted`` — the ensemble's modes of
every other vehicle present at the planning frame, from its recorded history (the
default on real data); ``log`` — the recorded futures (an oracle); ``none`` — the two-car
world.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from data.errors import DataError
from data.prediction import Prediction
from data.scene import Scene
from data.traffic import present
from planner.game.config import PlannerConfig
from planner.game.game import Agent
from planner.game.ranges import Ranges, ranges_from_prediction

from . import adapters
from .sources import FileData

NOISE_M = 0.4
K_NOISY = 6


def owed_stop(a) -> float:
    """The planner's ``stop_s`` of an :class:`data.scene.AgentScene` (``inf``: none)."""
    return math.inf if a.stop_s is None else a.stop_s


def planner_config(members, **kw) -> PlannerConfig:
    """The planner's configuration for a game of ``members`` (the scene's
    :class:`data.scene.AgentScene` s; ``kw``: :class:`PlannerConfig`'s fields): the
    paper's reward, and where some member owes a stop at the start frame the value at
    the horizon (``tail_steps = N``, :class:`planner.game.config.RewardConfig`): a car
    held at its line must be able to want to start again (design, *Stop lines*)."""
    cfg = PlannerConfig(**kw)
    if any(m.stop_s is not None for m in members):
        cfg = replace(cfg, reward=replace(cfg.reward, tail_steps=float(cfg.horizon)))
    return cfg


def agents(scene: Scene, gamma_ego: float, gamma_opponent: float) -> tuple[Agent, Agent]:
    def make(a, gamma):
        return Agent(a.path, float(np.clip(a.s0, 0, a.path.length)), a.v0, a.length, a.width,
                     gamma, scene.speed_limit_mps, owed_stop(a))
    return make(scene.ego, gamma_ego), make(scene.opponent, gamma_opponent)


def noisy_gt(scene: Scene, rng: np.random.Generator, sigma_m: float = NOISE_M,
             k: int = K_NOISY) -> Prediction:
    fut = scene.opponent.future[:30]
    if len(fut) < 25:
        raise DataError("the opponent's recorded future is shorter than the 2.5 s horizon")
    t0 = scene.pair.frame * scene.dt
    return Prediction.from_ground_truth(fut, scene.dt, t0, scene.pair.opponent_id, rng, k,
                                        sigma_m)


def heuristic_prediction(heuristic: str, fd: FileData, scene: Scene, rng: np.random.Generator,
                         checkpoint: str | Path | None = None,
                         noise_m: float = NOISE_M) -> Prediction | None:
    if heuristic == "none":
        return None
    if heuristic == "noisy-gt":
        return noisy_gt(scene, rng, noise_m)
    if heuristic == "learned":
        return adapters.learned_prediction(fd, scene, checkpoint)
    raise DataError(f"unknown heuristic {heuristic!r}")


def traffic_obstacles(kind: str, fd: FileData, scene: Scene, frame: int | None = None,
                      checkpoint=None, predict=None, frames: int | None = None) -> list:
    """:func:`obstacles_at` of a pair's scene (``frame``: default its start frame)."""
    from data.traffic import check_source
    check_source(kind)  # (a bad source fails before the scene is read)
    frame = scene.pair.frame if frame is None else frame
    return obstacles_at(kind, fd, scene.traffic, frame, scene.pair.case_id, checkpoint,
                        predict, frames)


def obstacles_at(kind: str, fd: FileData, tracks, frame: int, case_id=None,
                 checkpoint=None, predict=None, frames: int | None = None) -> list:
    """The :class:`data.traffic.Obstacle` s of ``tracks`` (a scene's traffic) that a
    planner at ``frame`` checks under ``kind``; ``predict``: a reusable
    :func:`adapters.traffic_predictor` of those tracks (else one is made when a vehicle
    is present); ``frames``: how far the log reaches (default: the planner's horizon and
    half a second)."""
    from data.traffic import check_source, log_obstacles, obstacles_from_prediction
    check_source(kind)
    if kind == "none":
        return []
    if kind == "log":
        return log_obstacles(tracks, frame, frames or TRAFFIC_LOG_FRAMES)
    if not present(tracks, frame):
        return []  # (without loading the predictor)
    predict = predict or adapters.traffic_predictor(fd, tracks, case_id, checkpoint)
    out = []
    for p in predict(frame):
        tr = next(t for t in tracks if t.track_id == p.agent_id)
        i = tr.index(frame)
        out += obstacles_from_prediction(p, tr.xy[i], float(tr.psi[i]), tr.length, tr.width)
    return out


TRAFFIC_LOG_FRAMES = 30  # 3 s of the log: the horizon and the age of a refreshed view


def loop_traffic(kind: str, fd: FileData, scene, duration_s: float, sim_dt: float,
                 checkpoint=None, every: int = 5, calibration=None):
    """The :class:`planner.loop.LoopTraffic` of a closed loop from the start of
    ``scene`` (a pair's :class:`data.scene.Scene` or a :class:`data.scene.GroupScene`):
    the world replays every other vehicle recorded over the loop and the planner's
    horizon; the planners see them as ``kind`` says (``predicted``: the ensemble at the
    loop's current frame, refreshed every ``every`` steps, fed to and scaled by
    ``calibration``, a :class:`phmcts.wiring.online.LoopCalibration`, where one is given).
    Obstacles are put on the loop's clock (t = 0 at the start frame)."""
    from dataclasses import replace

    from data.traffic import check_source, log_obstacles, traffic_tracks
    from planner.loop.loop_traffic import LoopTraffic
    check_source(kind)
    frame, members, case = _anchor(scene)
    step = int(round(sim_dt / scene.dt))
    frames = int(np.ceil(duration_s / scene.dt)) + TRAFFIC_LOG_FRAMES
    tracks = traffic_tracks(fd.tracks, members, frame, frames, case)
    t_start = frame * scene.dt

    def clock(obstacles):
        return [replace(o, t0=o.t0 - t_start) for o in obstacles]
    world = clock(log_obstacles(tracks, frame, frames))
    if kind != "predicted":
        return LoopTraffic(kind, world, every=every)
    from .online import calibrated_traffic
    predict = calibrated_traffic(adapters.traffic_predictor(fd, tracks, case, checkpoint),
                                 calibration)  # (loads lazily)

    def view(k: int):
        return clock(obstacles_at("predicted", fd, tracks, frame + k * step, case,
                                  predict=predict))
    return LoopTraffic(kind, world, view, every)


def _anchor(scene) -> tuple[int, tuple, int | None]:
    """``(start frame, the planned vehicles' ids, case)`` of a pair's or a group's scene."""
    if hasattr(scene, "group"):
        g = scene.group
        return g.frame, tuple(g.agent_ids), g.case_id
    p = scene.pair
    return p.frame, (p.ego_id, p.opponent_id), p.case_id


def ranges_for(pred: Prediction | None, opponent: Agent, cfg: PlannerConfig) -> Ranges | None:
    return None if pred is None else ranges_from_prediction(pred, opponent, cfg)


class ScenePlan(NamedTuple):
    """A planned scene: the plan, the heuristic's prediction and its ranges (``None``
    without a heuristic)."""

    result: object  # planner.search.Plan
    prediction: Prediction | None
    ranges: Ranges | None


def plan_scene(fd: FileData, scene: Scene, cfg: PlannerConfig, method: str, heuristic: str,
               iterations: int, seed: int, rng: np.random.Generator,
               *, gammas: tuple[float, float] = (0.5, 0.5), checkpoint=None,
               noise_m: float = NOISE_M, keep_tree: bool = False,
               obstacles=None) -> "ScenePlan":
    """Plans a mined scene: agents with ``gammas``, the heuristic's prediction (drawn from
    ``rng`` for noisy GT) as confidence ranges, then :func:`planner.search.plan.plan` (its
    result holding the tree with ``keep_tree``)."""
    from planner.search.plan import plan
    ego, opp = agents(scene, *gammas)
    pred = heuristic_prediction(heuristic, fd, scene, rng, checkpoint, noise_m)
    ranges = ranges_for(pred, opp, cfg)
    res = plan([ego, opp], cfg, method, ranges, heuristic, iterations, seed,
               keep_tree=keep_tree, obstacles=obstacles, t_root=scene.pair.frame * scene.dt)
    return ScenePlan(res, pred, ranges)


def game_value(res, scene: Scene, cfg: PlannerConfig, gammas: tuple[float, float],
               obstacles=None):
    """:class:`planner.values.BestResponse`: the plan's value in the Stackelberg
    game, against the opponent's exact best response to the ego's planned actions (amid
    the same ``obstacles`` as the plan)."""
    from planner.values.best_response import stackelberg_value
    return stackelberg_value(*agents(scene, *gammas), cfg, res.ego_actions, obstacles,
                             scene.pair.frame * scene.dt)


def scene_coupling(scene: Scene, cfg: PlannerConfig):
    """:class:`planner.game.Coupling` of a scene's start: whether it holds a game
    (egoism only, so the gammas do not enter)."""
    from planner.game.coupling import coupling
    from planner.game.game import game_arrays
    return coupling(game_arrays(agents(scene, 0.5, 0.5), cfg), cfg)


def opponent_errors(res, pred: Prediction | None, scene: Scene,
                    cfg: PlannerConfig) -> dict:
    """The planner as a joint predictor: distances ``[N]`` at the planning steps between
    the recorded opponent positions and (``inferred``) the opponent trajectory of the
    returned joint plan, (``prediction``) the heuristic's most probable mode (absent
    without a heuristic)."""
    k = int(round(cfg.dt / scene.dt))
    gt = scene.opponent.future[k - 1::k][:cfg.horizon]
    if len(gt) < cfg.horizon:
        raise DataError("the opponent's recorded future is shorter than the horizon")
    out = {"inferred": np.hypot(*(res.opponent_xy[1:] - gt).T)}
    if pred is not None:
        out["prediction"] = np.hypot(*(pred.resample(cfg.dt, cfg.horizon).most_likely()
                                       - gt).T)
    return out


def plan_errors(fd: FileData, scene: Scene, heuristic: str, iterations: int, seed: int,
                pair_index: int, *, gammas: tuple[float, float] = (0.5, 0.5), checkpoint=None,
                noise_m: float = NOISE_M, obstacles=None):
    """PH-MCTS on a mined scene with the default planner (the noisy-GT draw from
    ``Generator([seed, pair_index])``; amid ``obstacles``), then :func:`opponent_errors`. Returns
    ``(result, errors)``."""
    cfg = planner_config((scene.ego, scene.opponent))
    res, pred, _ = plan_scene(fd, scene, cfg, "ph-mcts", heuristic, iterations, seed,
                              np.random.default_rng([seed, pair_index]), gammas=gammas,
                              checkpoint=checkpoint, noise_m=noise_m, obstacles=obstacles)
    return res, opponent_errors(res, pred, scene, cfg)


def replay_of(scene: Scene):
    """The recorded opponent of ``scene`` from its start frame on, as the loop replays it
    (:class:`planner.loop.closed_loop.Replay`, ``--opponent-driver log``)."""
    from planner.loop.closed_loop import Replay
    o = scene.opponent
    if len(o.s) - o.start < 2:
        raise DataError("the opponent's recording ends at the start frame: nothing to replay")
    return Replay(o.s[o.start:], o.v[o.start:])


def idm_of(scene: Scene):
    """The IDM opponent of ``scene`` (``--opponent-driver idm``,
    :class:`planner.loop.idm.IdmOpponent`): it has the right of way where the start
    frame's rules give it the opponent, and follows the ego after a merge."""
    from planner.loop.idm import IdmOpponent
    return IdmOpponent(leads=scene.pair.leader == "opponent", merge=scene.pair.kind == "merge")


def driver_args(scene: Scene, driver: str) -> dict:
    """``{"replay", "idm"}`` of :func:`planner.loop.simulate` for the opponent ``driver``
    (:data:`planner.game.config.DRIVERS`) of ``scene``: the recording, the IDM driver, or
    neither (PH-MCTS plans)."""
    return {"replay": replay_of(scene) if driver == "log" else None,
            "idm": idm_of(scene) if driver == "idm" else None}


def recorded_outcome(scene: Scene, steps: int, agents, cfg: PlannerConfig,
                     sim_dt: float) -> dict:
    """:func:`planner.loop.outcomes.pair_outcome` of the two recorded humans over the
    first ``steps`` steps from the start frame (fewer where a recording ends): what the
    drivers the loop's cars stand for did (``agents``: the loop's, for sizes, paths and
    gammas)."""
    from planner.loop.outcomes import pair_outcome
    from planner.loop.sim_record import LoopStates
    e, o = scene.ego, scene.opponent
    n = min(steps + 1, len(e.s) - e.start, len(o.s) - o.start)
    cut = [slice(a.start, a.start + n) for a in (e, o)]

    def both(ego_rows, opp_rows):
        return np.stack([ego_rows[cut[0]], opp_rows[cut[1]]], 1)
    v = both(e.v, o.v)
    states = LoopStates(np.arange(n) * sim_dt, both(e.s, o.s), v,
                        np.concatenate([np.diff(v, axis=0) / sim_dt, np.zeros((1, 2))]),
                        both(e.track.xy, o.track.xy), both(e.track.psi, o.track.psi))
    return pair_outcome(states, agents, cfg, sim_dt, s_ip=(e.s_ip, o.s_ip))


REPLACED_SKIP = ("ego_realised_reward", "ego_max_lateral_accel_mps2")
"""Not reported of a recorded human: a reward at a gamma it has not, and a lateral
acceleration read off the curvature of a path fitted to its noisy positions (up to 17
m/s^2 on FT, where the planned cars keep to 4 by the game's envelope)."""


def replaced_outcome(scene: Scene, steps: int, agents, cfg: PlannerConfig,
                     sim_dt: float) -> dict:
    """The recorded ego's figures of :func:`recorded_outcome` (``ego_`` dropped, less
    :data:`REPLACED_SKIP`): what the human the loop's ego replaced did."""
    return {k.removeprefix("ego_"): v for k, v in recorded_outcome(
        scene, steps, agents, cfg, sim_dt).items()
        if k.startswith("ego_") and k not in REPLACED_SKIP}
