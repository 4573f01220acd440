"""What the synthetic layouts share: polyline geometry, lanelets, speed profiles, rows.

The roundabouts (:mod:`data.synthetic`) and the junctions (:mod:`data.synth_junction`)
build their maps from these pieces and drive their pair the same way
(:func:`pair_rows`): the priority vehicle cruises; the yielding one slows to 0.4 of its
speed so as to reach the conflict point ``gap`` seconds after the priority one (or, in
style ``go``, keeps its speed and arrives ``gap`` seconds after it would). Units: metres,
seconds, 10 Hz frames (:data:`data.tracks.FRAME_DT`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .maps import Lane, RoadMap, write_osm
from .outputs import write_atomic
from .refpath import ReferencePath
from .tracks import FRAME_DT, TrackTable, table_from_frame

CENTER = np.array([1000.0, 1000.0])  # the layouts' centre (the dataset's coordinate range)
SIZES = ((4.6, 1.8), (4.8, 1.9))  # (length, width) m of the pair's vehicles 1 and 2


def require_ranges(cfg, names) -> None:
    """Each of ``cfg``'s fields ``names`` is a ``(low, high)`` with ``0 < low <= high``
    (a ``ValueError`` naming it otherwise)."""
    for name in names:
        lo, hi = getattr(cfg, name)
        if not 0 < lo <= hi:
            raise ValueError(f"{type(cfg).__name__}.{name} must be 0 < low <= high")


def unit(a: float) -> np.ndarray:
    return np.array([np.cos(a), np.sin(a)])


def arc(r: float, a0: float, a1: float, step_m: float = 1.0) -> np.ndarray:
    """``[N, 2]``: the circle of radius ``r`` about :data:`CENTER` from angle ``a0`` to
    ``a1`` (rad), about ``step_m`` apart."""
    n = max(2, int(np.ceil(abs(a1 - a0) * r / step_m)) + 1)
    a = np.linspace(a0, a1, n)
    return CENTER + r * np.stack([np.cos(a), np.sin(a)], axis=1)


def bezier(p0, p1, p2, p3, n: int = 30) -> np.ndarray:
    t = np.linspace(0, 1, n)[:, None]
    return ((1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2
            + t ** 3 * p3)


def offset(center: np.ndarray, d: float) -> np.ndarray:
    """Polyline offset by ``d`` to the left of its direction."""
    t = np.gradient(center, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return center + d * np.stack([-t[:, 1], t[:, 0]], axis=1)


def lane(lane_id: int, center: np.ndarray, w: float, left: str, right: str) -> Lane:
    return Lane(lane_id, offset(center, w / 2), offset(center, -w / 2), center, left, right)


def chain(road_map: RoadMap, ids: list[int]) -> ReferencePath:
    """The centerline path along the lanelets ``ids`` in order (joints de-duplicated)."""
    pts = np.concatenate([road_map.lane(ids[0]).centerline]
                         + [road_map.lane(i).centerline[1:] for i in ids[1:]])
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-6])
    return ReferencePath(pts[keep])


def profile(v_cruise: float, s_total: float, s_yield: float | None, t_yield: float | None,
            v_yield: float, accel: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Arc length and speed at 10 Hz: cruise, or slow to ``v_yield`` reaching ``s_yield``
    at ``t_yield``, then accelerate back to cruise."""
    s, v, out_s, out_v, t = 0.0, v_cruise, [], [], 0.0
    while s < s_total:
        out_s.append(s)
        out_v.append(v)
        if s_yield is not None and s < s_yield:
            remaining_t = max(t_yield - t, FRAME_DT)
            v_target = 2 * (s_yield - s) / remaining_t - v_yield
            v = float(np.clip(v_target, v_yield, v_cruise))
        else:
            v = min(v_cruise, v + accel * FRAME_DT)
        s += v * FRAME_DT
        t += FRAME_DT
    return np.asarray(out_s), np.asarray(out_v)


def track_rows(track_id: int, first_frame: int, path: ReferencePath, s: np.ndarray,
               v: np.ndarray, size: tuple[float, float], noise: np.ndarray) -> pd.DataFrame:
    xy = path.xy(s) + noise
    psi = path.heading(s)
    frames = first_frame + np.arange(len(s))
    return pd.DataFrame({
        "track_id": track_id, "frame_id": frames, "timestamp_ms": frames * 100,
        "agent_type": "car", "x": xy[:, 0], "y": xy[:, 1], "vx": v * np.cos(psi),
        "vy": v * np.sin(psi), "psi_rad": psi, "length": size[0], "width": size[1]})


def pair_drive(paths: tuple[ReferencePath, ReferencePath], conflict_xy: np.ndarray,
               speeds: tuple[float, float], gap: float, style: str
               ) -> list[tuple]:
    """How the pair drives (see the module docstring): vehicle 1 (the priority one) on
    ``paths[0]`` at ``speeds[0]``; vehicle 2 on ``paths[1]``, reaching ``conflict_xy``
    ``gap`` s after it. Both start at frame 1 or later: the one that needs longer to the
    conflict starts at frame 1 and the other's first frame is chosen to meet the gap.
    Returns ``[(first frame, path, s, v, size)] * 2``."""
    (p1, p2), (v1, v2) = paths, speeds
    s1_conf, s2_conf = float(p1.project(conflict_xy)[0]), float(p2.project(conflict_xy)[0])
    s1, vv1 = profile(v1, p1.length, None, None, v1)
    t1 = float(np.interp(s1_conf, s1, np.arange(len(s1)) * FRAME_DT))
    # its nominal travel time to the conflict point (a yielding driver slows on the way)
    lead_in = s2_conf / v2 if style == "go" else 4.0 + s2_conf / v2
    raw = int(round((t1 + gap - lead_in) / FRAME_DT))
    delay, first = max(0, -raw), max(0, raw)  # vehicle 1 waits where 2 needs longer
    if style == "go":  # keeps its speed through the conflict, yielding to nobody
        s2, vv2 = profile(v2, p2.length, None, None, v2)
    else:
        t_yield = delay * FRAME_DT + t1 + gap - first * FRAME_DT
        s2, vv2 = profile(v2, p2.length, s2_conf, t_yield, 0.4 * v2)
    return [(1 + delay, p1, s1, vv1, SIZES[0]), (1 + first, p2, s2, vv2, SIZES[1])]


def drive_rows(drive: list[tuple], rng: np.random.Generator, noise_m: float
               ) -> list[pd.DataFrame]:
    """The pair's rows (track ids 1 and 2), position noise drawn from ``rng``."""
    return [track_rows(i + 1, first, path, s, v, size, rng.normal(0, noise_m, (len(s), 2)))
            for i, (first, path, s, v, size) in enumerate(drive)]


@dataclass(frozen=True)
class SyntheticScene:
    road_map: RoadMap
    frame: pd.DataFrame  # the track CSV's rows, columns data.tracks.COLUMNS
    name: str = "SYN_Roundabout"  # the scenario's name in the release layout

    def write(self, root: str | Path, file: int = 0) -> Path:
        """Writes the release layout under ``root`` (the map, and the tracks as file
        ``file``); returns the track file's path."""
        root = Path(root)
        csv = root / "recorded_trackfiles" / self.name / f"vehicle_tracks_{file:03d}.csv"
        write_atomic(csv, lambda tmp: self.frame.to_csv(tmp, index=False,
                                                        float_format="%.3f"))
        write_osm(self.road_map, root / "maps" / f"{self.name}.osm")
        return csv

    def tracks(self) -> TrackTable:
        """The tracks, validated exactly as a loaded CSV would be."""
        return table_from_frame(self.frame, f"{self.name}/vehicle_tracks_000")
