"""Right of way at a pair's start frame, decided from what is known then.

The mined pair's *leader* (:mod:`data.mining`) is the vehicle that the road's rules give
priority; the planner plays the game with it as the leader. Nothing a predictor could
not know at the start frame may decide it, so the order in which the two humans then
actually passed is never used (it is reported beside, as a check of how often drivers
took the priority the rule gives them). The rules, first that applies:

1. ``map`` (right of way): exactly one of the two paths runs, in the ``lookback_m``
   before the interaction point, on a lanelet that yields under one of the map's
   right-of-way regulatory elements: the other one leads. Likewise at an all-way stop
   when exactly one of the two still has a stop line before the conflict: the other
   one is already past its line, inside the junction, and leads.
2. ``stop`` (all-way stop): both paths cross a stop line of one of the map's all-way
   stops before the interaction point: the first to reach its stop line leads (first
   come, first served). A vehicle *reaches* its line when its centre comes within
   ``half its length + STOP_REACH_M`` of it; a time at or before the start frame is
   the recorded one (the past is known); a later one is its free-drive arrival from
   the start state (below). Equal times: the nearer to the interaction point leads.
3. ``free`` (first come, first served, where the map says nothing): the earlier
   free-drive arrival at the interaction point from the start state.

**Owed stops** (the planner's stop rule, :func:`owed_stop_s`): a vehicle whose path
crosses an all-way-stop line before its interaction point owes a stop there: its centre
may not pass the point where its front reaches the line until it has *stopped*, at
most :data:`STOP_SPEED_MPS` with its front at most :data:`STOP_ZONE_M` before the line.
What it did before the start frame is known: a vehicle that already stopped, or whose
front is past the line, owes nothing; nor does one that can no longer stop before it at
:data:`STOP_DECEL_MPS2` (the planner's strongest braking: a stop it could not plan is
one the driver had missed before the start frame, not one the planner fails).

**Free-drive arrival**: each vehicle accelerates at ``FREE_ACCEL_MPS2`` from its speed
at the start frame, capped at the speed limit, as it would with the road to itself
(:func:`free_drive_time_s`; the contested start's model, :mod:`data.contest`). Unlike a
constant velocity, it does not count a driver creeping at 1 m/s as one who needs 10 s.
"""

from __future__ import annotations

import math

import numpy as np

from .mapmatch import lanes_before

RULES = ("map", "stop", "free", "lane")
FREE_ACCEL_MPS2 = 1.0
STOP_REACH_M = 1.0
STOP_SPEED_MPS = 0.5  # at most this fast counts as stopped (tracked speeds jitter ~0.2)
STOP_ZONE_M = 3.0  # a stop counts with the front at most this far before the line
STOP_DECEL_MPS2 = 3.0  # the planner's strongest braking (PlannerConfig.actions, tested)
DEFAULT_SPEED_LIMIT = 25 * 0.44704  # m/s, used when the map has no speed limit


def speed_limit_mps(road_map) -> float:
    """The map's speed limit, or :data:`DEFAULT_SPEED_LIMIT` without one."""
    limit = road_map.speed_limit_mps if road_map and road_map.speed_limit_mps else None
    return limit or DEFAULT_SPEED_LIMIT


def free_drive_time_s(distance_m: float, speed_mps: float, accel_mps2: float,
                      vmax_mps: float) -> float:
    """Seconds to cover ``distance_m`` from ``speed_mps`` at ``accel_mps2`` (> 0), the
    speed capped at ``vmax_mps``."""
    v = min(max(speed_mps, 0.0), vmax_mps)
    if distance_m <= 0:
        return 0.0
    t_top = (vmax_mps - v) / accel_mps2
    d_top = v * t_top + 0.5 * accel_mps2 * t_top ** 2
    if distance_m <= d_top:
        return (-v + math.sqrt(v * v + 2 * accel_mps2 * distance_m)) / accel_mps2
    return t_top + (distance_m - d_top) / vmax_mps


def stop_and_go_time_s(stop_m: float, distance_m: float, speed_mps: float,
                       accel_mps2: float, vmax_mps: float) -> float:
    """Free-drive arrival at ``distance_m`` of a vehicle that owes a stop ``stop_m``
    ahead: the quickest way to come to rest there changing speed at most ``accel_mps2``
    either way (speed up, perhaps cruise at ``vmax_mps``, brake; a vehicle already too
    fast for that brakes at once, uniformly), then :func:`free_drive_time_s` from rest
    over the rest of the way."""
    v = min(max(speed_mps, 0.0), vmax_mps)
    rest = free_drive_time_s(distance_m - max(stop_m, 0.0), 0.0, accel_mps2, vmax_mps)
    if stop_m <= 0:
        return rest
    if v * v / (2 * accel_mps2) >= stop_m:
        return 2 * stop_m / v + rest
    peak = math.sqrt(accel_mps2 * stop_m + 0.5 * v * v)
    if peak <= vmax_mps:
        return (2 * peak - v) / accel_mps2 + rest
    run = stop_m - (2 * vmax_mps ** 2 - v * v) / (2 * accel_mps2)
    return (2 * vmax_mps - v) / accel_mps2 + run / vmax_mps + rest


def stop_line_before(path, s_ip: float, road_map, lookback_m: float) -> float | None:
    """:func:`stop_line_s` with the lanes matched along ``path`` in the ``lookback_m``
    before ``s_ip`` (:func:`data.mapmatch.lanes_before`); None where the map (or no
    map) has no all-way stop."""
    if road_map is None or not road_map.stops:
        return None
    return stop_line_s(path, s_ip, lanes_before(path, s_ip, road_map, lookback_m), road_map,
                       lookback_m)


def stop_line_s(path, s_ip: float, lanes: np.ndarray, road_map, lookback_m: float,
                near_m: float = 1.0) -> float | None:
    """The arc length on ``path`` (a :class:`data.refpath.ReferencePath`) of the last
    all-way-stop line it crosses (comes within ``near_m`` of) in the ``lookback_m``
    before ``s_ip``, or None; ``lanes [n]``: the lanelet ids matched along that stretch
    (a line counts only for a lanelet the path runs on)."""
    on = set(lanes.tolist())
    lines = [line for stop in road_map.stops for lane, line in zip(stop.lanelets, stop.lines)
             if lane in on]
    if not lines:
        return None
    s = np.arange(max(0.0, s_ip - lookback_m), s_ip + 1e-9, 0.25)
    pts = path.xy(s)
    best = None
    for line in lines:
        d = _distance_to_polyline(pts, line)
        k = int(np.argmin(d))
        if d[k] <= near_m and (best is None or s[k] > best):
            best = float(s[k])
    return best


def _distance_to_polyline(pts: np.ndarray, line: np.ndarray) -> np.ndarray:
    """``[n]`` distances of ``pts [n, 2]`` to the polyline ``line [m, 2]``."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("nmk,mk->nm", pts[:, None] - a[None], ab)
                / np.maximum(np.einsum("mk,mk->m", ab, ab), 1e-12), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(pts[:, None] - closest, axis=-1).min(axis=1)


def agreement(pairs) -> dict:
    """Per rule, how often the recording's order agrees with the rule's leader:
    ``{rule: {"pairs", "recorded_agrees"}}`` over mined pairs (the check of the rules;
    the recorded order decides nothing)."""
    out = {}
    for rule in RULES:
        rows = [p for p in pairs if p.rule == rule]
        if rows:
            agree = sum(p.recorded_first == p.leader for p in rows)
            out[rule] = {"pairs": len(rows), "recorded_agrees": round(agree / len(rows), 4)}
    return out


def stop_arrival_s(s: np.ndarray, frames: np.ndarray, s_stop: float, start: int,
                   length_m: float, speed_mps: float, vmax_mps: float, dt: float) -> float:
    """Seconds from the start frame to the vehicle's reaching its stop line at arc
    length ``s_stop`` (<= 0: reached at or before the start, as recorded): ``s [n]`` its
    arc length at its recorded ``frames [n]``, ``speed_mps`` its speed at the start."""
    reach = s_stop - 0.5 * length_m - STOP_REACH_M
    i0 = int(np.searchsorted(frames, start))
    past = np.flatnonzero(s[:i0 + 1] >= reach)
    if len(past):
        return float(frames[past[0]] - start) * dt
    return free_drive_time_s(reach - float(s[i0]), speed_mps, FREE_ACCEL_MPS2, vmax_mps)


def stopped_at(stop_s, s, v):
    """Whether a vehicle at ``(s, v)`` (scalars or arrays) has stopped for the stop point
    ``stop_s``: at most :data:`STOP_SPEED_MPS`, its front at most :data:`STOP_ZONE_M`
    before the line (the compiled game's :func:`planner.game.safety.limit_after` is
    this test with the same constants compiled in)."""
    return (v <= STOP_SPEED_MPS) & (s >= stop_s - STOP_ZONE_M)


def owed_stop_s(s_line: float, s: np.ndarray, v: np.ndarray, start: int,
                length_m: float) -> float | None:
    """The arc length the vehicle's centre may not pass before it stops (its front on the
    line at arc length ``s_line``), or None: its front past the line at the start frame,
    a stop it can no longer make at :data:`STOP_DECEL_MPS2`, or one already made in its
    recorded past (``s [n]``, ``v [n]`` along its path, index ``start`` the start frame;
    nothing after it is read)."""
    stop = s_line - 0.5 * length_m
    v0 = max(float(v[start]), 0.0)
    if s[start] + v0 * v0 / (2 * STOP_DECEL_MPS2) > stop:
        return None
    past_s, past_v = s[:start + 1], v[:start + 1]
    if np.any(stopped_at(stop, past_s, past_v)):
        return None
    return float(stop)
