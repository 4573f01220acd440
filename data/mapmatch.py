"""Matching recorded paths to lanelets.

A point is matched to a lanelet when the lanelet's polygon contains it and the lanelet's
centerline direction there is within ``max_angle`` of the direction of travel (overlapping
lanelets in a roundabout's junction are told apart by direction). Where several match,
the one already being followed wins, then a successor of it (its centerline starts where
the current one ends), then the first in map order.
"""

from __future__ import annotations

import numpy as np

from .maps import Lane, RoadMap
from .refpath import ReferencePath

JOIN_TOLERANCE_M = 1.5


def _lane_heading(lane: Lane, xy: np.ndarray) -> float:
    c = lane.centerline
    if len(c) < 2:
        return 0.0
    d = np.hypot(*(c - xy).T)
    i = int(min(np.argmin(d), len(c) - 2))
    v = c[i + 1] - c[i]
    return float(np.arctan2(v[1], v[0]))


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def _is_successor(a: Lane, b: Lane) -> bool:
    return float(np.hypot(*(a.centerline[-1] - b.centerline[0]))) < JOIN_TOLERANCE_M


def match_points(road_map: RoadMap, xy: np.ndarray, heading: np.ndarray,
                 max_angle: float = np.pi / 3) -> np.ndarray:
    """Lanelet id for each point ``xy [n, 2]`` travelling at ``heading [n]``; -1 if none."""
    inside = road_map.lanes_at(xy)
    out = np.full(len(xy), -1, dtype=np.int64)
    current: Lane | None = None
    for i, p in enumerate(np.atleast_2d(xy)):
        cands = [road_map.lanes[j] for j in np.flatnonzero(inside[i])
                 if _angle_diff(_lane_heading(road_map.lanes[j], p), heading[i]) <= max_angle]
        if not cands:
            current = None
            continue
        pick = next((c for c in cands if current is not None and c.id == current.id), None)
        if pick is None and current is not None:
            pick = next((c for c in cands if _is_successor(current, c)), None)
        current = pick or cands[0]
        out[i] = current.id
    return out


def lanes_before(path: ReferencePath, s_ip: float, road_map: RoadMap,
                 lookback_m: float) -> np.ndarray:
    """The lanelet ids matched every metre of ``path`` in the ``lookback_m`` before arc
    length ``s_ip``."""
    s = np.arange(max(0.0, s_ip - lookback_m), s_ip + 1e-9, 1.0)
    return match_points(road_map, path.xy(s), path.heading(s))


def lane_sequence(ids: np.ndarray) -> list[int]:
    """Distinct consecutive lanelet ids, unmatched points (-1) skipped."""
    seq: list[int] = []
    for i in ids:
        if i >= 0 and (not seq or seq[-1] != i):
            seq.append(int(i))
    return seq


def _drop_detours(road_map: RoadMap, seq: list[int]) -> list[int]:
    """Removes a lanelet that breaks the chain when its neighbours join without it (two
    overlapping lanelets at a fork: the point matched the branch not taken)."""
    out = list(seq)
    i = 1
    while i < len(out) - 1:
        a, b, c = (road_map.lane(x) for x in out[i - 1:i + 2])
        if not _is_successor(b, c) and _is_successor(a, c):
            del out[i]
        else:
            i += 1
    return out


def centerline_path(road_map: RoadMap, path: ReferencePath, spacing_m: float = 1.0,
                    end_slack_m: float = 3.0) -> tuple[ReferencePath, list[int]] | None:
    """The chain of lanelet centerlines a recorded ``path`` follows, or ``None``.

    ``None`` when some stretch of the path (beyond ``end_slack_m`` at either end, where a
    recording may start on a lanelet's edge) is on no lanelet, the chain has a break (a
    lane change or a lanelet missing from the map) or a lanelet repeats.
    """
    s = np.arange(0.0, path.length, spacing_m)
    ids = match_points(road_map, path.xy(s), path.heading(s))
    inner = (s >= end_slack_m) & (s <= path.length - end_slack_m)
    if not inner.any() or np.any(ids[inner] < 0):
        return None
    seq = _drop_detours(road_map, lane_sequence(ids))
    if len(set(seq)) != len(seq):
        return None
    lanes = [road_map.lane(i) for i in seq]
    if not all(_is_successor(a, b) for a, b in zip(lanes, lanes[1:])):
        return None
    pts = [lanes[0].centerline] + [b.centerline[1:] for b in lanes[1:]]
    pts = np.concatenate(pts)
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-6])
    return ReferencePath(pts[keep]), seq
