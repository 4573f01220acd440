"""What the controlled car observes, as Gymnasium spaces (issue 46).

Every figure is in path coordinates or the controlled car's own frame, normalised to
O(1) and clipped to ``[-CLIP, CLIP]`` (the spaces' bounds), so that a policy learned on
one layout reads another alike:

* ``self`` and ``other`` ``[8]`` (:data:`CAR_FIELDS`), each car along its own path:
  progress ``s / path length``; speed / 10 m/s; distance to its interaction point / 20 m
  (negative once past); distance to the stop line it still owes / 20 m (3: none); the
  path's curvature at the car and 10 and 20 m ahead, x 10 m; the acceleration it
  achieved over the last step / 3 m/s^2.
* ``traffic`` ``[8, 6]``: the :data:`TRAFFIC_SLOTS` nearest recorded vehicles within
  :data:`TRAFFIC_RANGE_M` (nearest first), in the controlled car's frame (x ahead, y
  left): ``dx, dy`` / 50 m, the cosine and sine of their heading relative to it, their
  speed / 10 m/s and 1 (0 in an empty slot, every field 0).
* ``prediction`` ``[6, 5, 4]`` (only with ``prediction=True``: it costs a call of the
  predictor a step): the predictor's K = 6 modes of the other car at the planner's 5
  steps of 0.5 s, in the controlled car's frame: ``dx, dy`` / 50 m, the along-path
  standard deviation / 5 m, and the mode's probability (repeated over the steps).

:func:`flat_size` and :class:`phmcts.env.FlattenObservation` give the flattened ``Box``.
"""

from __future__ import annotations

import math

import numpy as np

CLIP = 5.0
CAR_FIELDS = ("progress", "speed", "to_conflict", "to_stop_line", "curvature_0",
              "curvature_10", "curvature_20", "last_accel")
TRAFFIC_SLOTS = 8
TRAFFIC_FIELDS = ("dx", "dy", "cos_heading", "sin_heading", "speed", "present")
TRAFFIC_RANGE_M = 50.0
MODES, STEPS = 6, 5


def spaces(prediction: bool):
    """The observation's ``gymnasium.spaces.Dict``."""
    from gymnasium import spaces as sp
    box = lambda *shape: sp.Box(-CLIP, CLIP, shape=shape, dtype=np.float32)  # noqa: E731
    parts = {"self": box(len(CAR_FIELDS)), "other": box(len(CAR_FIELDS)),
             "traffic": box(TRAFFIC_SLOTS, len(TRAFFIC_FIELDS))}
    if prediction:
        parts["prediction"] = box(MODES, STEPS, 4)
    return sp.Dict(parts)


def flat_size(prediction: bool) -> int:
    return 2 * len(CAR_FIELDS) + TRAFFIC_SLOTS * len(TRAFFIC_FIELDS) + (
        MODES * STEPS * 4 if prediction else 0)


def car_block(path, s: float, v: float, s_ip: float, stop_s: float, a_last: float
              ) -> np.ndarray:
    """``[8]``: one car's fields (module docstring)."""
    kappa = path.curvature(np.array([s, s + 10.0, s + 20.0]))
    stop = 3.0 if not math.isfinite(stop_s) else (stop_s - s) / 20.0
    return np.array([s / path.length, v / 10.0, (s_ip - s) / 20.0, stop, *(10.0 * kappa),
                     a_last / 3.0])


def _frame(x: float, y: float, h: float, xy: np.ndarray) -> np.ndarray:
    """``[n, 2]``: points ``xy`` in the frame at ``(x, y)`` with heading ``h``."""
    c, s = math.cos(h), math.sin(h)
    d = np.asarray(xy, float) - (x, y)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def traffic_block(pose, xy: np.ndarray, heading: np.ndarray, speed: np.ndarray,
                  ok: np.ndarray) -> np.ndarray:
    """``[8, 6]``: the nearest recorded vehicles (``xy [V, 2]``, ``heading [V]``,
    ``speed [V]``, ``ok [V]`` present) around the controlled car at ``pose = (x, y, h)``."""
    out = np.zeros((TRAFFIC_SLOTS, len(TRAFFIC_FIELDS)))
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return out
    rel = _frame(*pose, xy[idx])
    dist = np.hypot(rel[:, 0], rel[:, 1])
    keep = np.argsort(dist, kind="stable")[:TRAFFIC_SLOTS]
    keep = keep[dist[keep] <= TRAFFIC_RANGE_M]
    for slot, j in enumerate(keep):
        dh = float(heading[idx[j]]) - pose[2]
        out[slot] = (rel[j, 0] / 50.0, rel[j, 1] / 50.0, math.cos(dh), math.sin(dh),
                     float(speed[idx[j]]) / 10.0, 1.0)
    return out


def prediction_block(pose, pred) -> np.ndarray:
    """``[6, 5, 4]``: a :class:`data.prediction.Prediction` of the other car resampled
    to the planner's steps (fewer modes: the rest zero)."""
    out = np.zeros((MODES, STEPS, 4))
    if pred is None:
        return out
    k = min(MODES, len(pred.probs))
    rel = _frame(*pose, pred.modes[:k, :STEPS])
    sd = np.sqrt(np.maximum(np.trace(pred.covs[:k, :STEPS], axis1=-2, axis2=-1), 0) / 2)
    n = rel.shape[1]
    out[:k, :n, :2] = rel / 50.0
    out[:k, :n, 2] = sd / 5.0
    out[:k, :n, 3] = np.asarray(pred.probs[:k])[:, None]
    return out


def clipped(obs: dict) -> dict:
    """The observation as the spaces hold it: float32, clipped to ``[-CLIP, CLIP]``."""
    return {k: np.clip(np.nan_to_num(v), -CLIP, CLIP).astype(np.float32)
            for k, v in obs.items()}


def flatten(obs: dict) -> np.ndarray:
    """``[flat_size]``: the blocks in the order self, other, traffic, prediction."""
    keys = [k for k in ("self", "other", "traffic", "prediction") if k in obs]
    return np.concatenate([obs[k].ravel() for k in keys]).astype(np.float32)


def observe(loop, stepper, prediction: bool, who: int = 0) -> dict:
    """The observation of car ``who`` (0 the loop's ego, 1 its opponent) of the pair's
    loop ``loop`` at the state of its :class:`planner.loop.skeleton.Stepper` (module
    docstring)."""
    from planner.loop.skeleton import poses
    st, k, dt = stepper.st, stepper.k, loop.sim.sim_dt
    cars = car_blocks(stepper, (loop.ego, loop.opponent), loop.s_ip, loop.outcome.owed, dt)
    pose = poses(loop.g0, st)[who]
    out = {"self": cars[who], "other": cars[1 - who], "traffic": world_block(loop, stepper, pose)}
    if prediction:
        pred = loop.prediction(1 - who, st, k * dt)
        out["prediction"] = prediction_block(pose, None if pred is None else
                                             pred.resample(0.5, STEPS))
    return clipped(out)


def car_blocks(stepper, agents, s_ip, owed, dt: float) -> list[np.ndarray]:
    """``[M] x [8]``: every planned car's fields at the stepper's state (``agents``:
    :class:`planner.game.Agent` s, ``s_ip`` and ``owed`` per car)."""
    st = stepper.st
    v_prev = stepper.speeds[-2] if len(stepper.speeds) > 1 else st[:, 1]
    return [car_block(a.path, float(st[i, 0]), float(st[i, 1]), s_ip[i], owed[i],
                      float(st[i, 1] - v_prev[i]) / dt) for i, a in enumerate(agents)]


def world_block(loop, stepper, pose) -> np.ndarray:
    """``[8, 6]``: the recorded traffic of the loop's world around ``pose``."""
    w, dt = loop.world, loop.sim.sim_dt
    if not (w.obstacles and w.xy):
        return np.zeros((TRAFFIC_SLOTS, len(TRAFFIC_FIELDS)))
    xy, heading = w.xy[-1], w.heading[-1]
    before = w.xy[-2] if len(w.xy) > 1 else w.poses(stepper.k + 1)[0]
    speed = np.nan_to_num(np.hypot(*(xy - before).T) / dt)
    return traffic_block(pose, xy, heading, speed, np.isfinite(xy[:, 0]))


def render(loop, road_map, agents) -> np.ndarray:
    """``[H, W, 3]`` uint8: the map's lanes, the planned cars' boxes (``agents``, the
    first, the controlled car, blue; the others red) and the recorded traffic (grey) at
    the loop's present step."""
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.patches import Rectangle
    fig = Figure(figsize=(4, 4), dpi=80)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for lane in (road_map.lanes if road_map else ()):
        ax.plot(*lane.centerline.T, color="0.8", lw=0.8)
    xy = loop.rec.rec["xy"][-1]
    heading = loop.rec.rec["heading"][-1]
    w = loop.world
    boxes = [(xy[i], heading[i], a.length, a.width, "tab:red" if i else "tab:blue")
             for i, a in enumerate(agents)]
    if w.xy:
        boxes += [(p, h, o.length, o.width, "0.5") for p, h, o in
                  zip(w.xy[-1], w.heading[-1], w.obstacles) if np.isfinite(p[0])]
    for (x, y), h, length, width, color in boxes:
        c, s = np.cos(h), np.sin(h)
        corner = (x - c * length / 2 + s * width / 2, y - s * length / 2 - c * width / 2)
        ax.add_patch(Rectangle(corner, length, width, angle=float(np.degrees(h)), color=color))
    ax.set_xlim(xy[0][0] - 40, xy[0][0] + 40)
    ax.set_ylim(xy[0][1] - 40, xy[0][1] + 40)
    ax.set_aspect("equal")
    ax.set_axis_off()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
