"""A synthetic single-lane roundabout with one circulating and one entering vehicle.

The embedded default scene (``phmcts demo``) and the fixture for tests that must run
without the dataset. It produces the same types as the real loaders (a
:class:`~data.maps.RoadMap` and a :class:`~data.tracks.TrackTable`) and can write them in
the release layout (``maps/<name>.osm`` + ``recorded_trackfiles/<name>/vehicle_tracks_000.csv``)
so that every loader is exercised on it.

Geometry: centre (1000, 1000) (the dataset's coordinate range), ring centerline radius
``ring_radius_m``, counter-clockwise (right-hand) traffic, four arms at 0/90/180/270 deg.
Each arm has an entry lanelet joining the ring ``junction_deg`` after the arm at
``entry_angle_deg`` to it (so a vehicle waiting at the entry stays clear of the ring) and
an exit lanelet leaving ``junction_deg`` before it at the same angle; every entry lanelet yields
(a right-of-way regulatory element) to the ring lanelet it joins.

Traffic: the circulating vehicle enters at the 270 deg arm and leaves at 90 deg; the
entering vehicle comes in at 0 deg, yields, and merges behind it ``gap_s`` seconds later,
leaving at 180 deg (``entering_style="go"``: it does not yield, see
:data:`ENTERING_STYLES`). Speeds and the gap are drawn from the ``Generator`` passed in.
``traffic = n`` adds vehicles 3 .. n + 2 (none by default): copies of the pair shifted
in time, ``(circulating, +4 s), (entering, +4 s), (circulating, -4 s), (entering, -4 s),
(circulating, +8 s), ...`` (a copy recorded from frame 1 when its shift would start it
earlier), so that each vehicle of the pair has a queued leader and follower on its
route and the ring's merge order stays the pair's (every merge 1.5 s or more from the
next); the copies' noise is drawn after the pair's values, so a seed gives the same
pair with or without them. Background traffic for the traffic checks, not a game.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import require_positive
from .maps import Lane, RightOfWay, RoadMap, write_osm
from .outputs import write_atomic
from .refpath import ReferencePath
from .tracks import COLUMNS, FRAME_DT, TrackTable, table_from_frame

CENTER = np.array([1000.0, 1000.0])
NAME = "SYN_Roundabout"
TRAFFIC_SHIFT_FRAMES = 40  # 4 s between the pair and its copies
ENTERING_STYLES = ("yield", "go")
"""How the entering car was driven: slowing to 0.4 of its speed to merge ``gap_s``
behind the circulating one (the default, a driver who yields), or at its speed
throughout, reaching the merge ``gap_s`` after the circulating car would (``go``: a
driver who takes the gap whatever the other does; a built scene for issue 44)."""


@dataclass(frozen=True)
class SyntheticConfig:
    ring_radius_m: float = 20.0
    lane_width_m: float = 4.0
    arm_length_m: float = 70.0
    junction_deg: float = 25.0
    entry_angle_deg: float = 30.0
    circulating_speed_mps: tuple[float, float] = (6.0, 7.5)
    entering_speed_mps: tuple[float, float] = (7.0, 9.0)
    gap_s: tuple[float, float] = (1.5, 2.5)
    position_noise_m: float = 0.0
    traffic: int = 0
    entering_style: str = "yield"

    def __post_init__(self) -> None:
        require_positive(self, ("ring_radius_m", "lane_width_m", "arm_length_m",
                                "junction_deg"), ValueError)
        for name in ("circulating_speed_mps", "entering_speed_mps", "gap_s"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"SyntheticConfig.{name} must be 0 < low <= high")
        if self.position_noise_m < 0:
            raise ValueError("SyntheticConfig.position_noise_m must be >= 0")
        if not 0 <= self.traffic <= 50:
            raise ValueError("SyntheticConfig.traffic must be 0 to 50 vehicles")
        if self.entering_style not in ENTERING_STYLES:
            raise ValueError(f"SyntheticConfig.entering_style must be one of "
                             f"{', '.join(ENTERING_STYLES)}")


def _unit(a: float) -> np.ndarray:
    return np.array([np.cos(a), np.sin(a)])


def _arc(r: float, a0: float, a1: float, step_m: float = 1.0) -> np.ndarray:
    n = max(2, int(np.ceil(abs(a1 - a0) * r / step_m)) + 1)
    a = np.linspace(a0, a1, n)
    return CENTER + r * np.stack([np.cos(a), np.sin(a)], axis=1)


def _bezier(p0, p1, p2, p3, n: int = 30) -> np.ndarray:
    t = np.linspace(0, 1, n)[:, None]
    return ((1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2
            + t ** 3 * p3)


def _offset(center: np.ndarray, d: float) -> np.ndarray:
    """Polyline offset by ``d`` to the left of its direction."""
    t = np.gradient(center, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return center + d * np.stack([-t[:, 1], t[:, 0]], axis=1)


def _lane(lane_id: int, center: np.ndarray, w: float, left: str, right: str) -> Lane:
    return Lane(lane_id, _offset(center, w / 2), _offset(center, -w / 2), center, left, right)


def _arm_lanes(cfg: SyntheticConfig, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit centerlines of the arm at angle ``phi`` (rad)."""
    r, w, j = cfg.ring_radius_m, cfg.lane_width_m, np.radians(cfg.junction_deg)
    radial, tangent = _unit(phi), _unit(phi + np.pi / 2)
    far, near = r + cfg.arm_length_m, r + 2.0 * w
    entry_far, entry_near = CENTER + far * radial + 0.5 * w * tangent, \
        CENTER + near * radial + 0.5 * w * tangent
    merge = CENTER + r * _unit(phi + j)
    k = 0.45 * np.linalg.norm(merge - entry_near)
    a = np.radians(cfg.entry_angle_deg)
    arrive = _unit(phi + j + np.pi / 2 - a)  # the ring's direction turned outwards by a
    entry = np.concatenate([
        np.linspace(entry_far, entry_near, 20)[:-1],
        _bezier(entry_near, entry_near - k * radial, merge - k * arrive, merge)])
    diverge = CENTER + r * _unit(phi - j)
    leave = _unit(phi - j + np.pi / 2 - a)
    exit_near, exit_far = CENTER + near * radial - 0.5 * w * tangent, \
        CENTER + far * radial - 0.5 * w * tangent
    exit_ = np.concatenate([
        _bezier(diverge, diverge + k * leave, exit_near - k * radial, exit_near),
        np.linspace(exit_near, exit_far, 20)[1:]])
    return entry, exit_


def build_map(cfg: SyntheticConfig) -> RoadMap:
    """The roundabout's lanelets: 8 ring sections, 4 entries, 4 exits (ids 1..16)."""
    r, w, j = cfg.ring_radius_m, cfg.lane_width_m, np.radians(cfg.junction_deg)
    lanes, rules = [], []
    for k in range(4):
        phi = k * np.pi / 2
        junction = _arc(r, phi - j, phi + j)
        between = _arc(r, phi + j, phi + np.pi / 2 - j)
        lanes.append(_lane(1 + 2 * k, junction, w, "curbstone", "virtual"))
        lanes.append(_lane(2 + 2 * k, between, w, "curbstone", "curbstone"))
        entry, exit_ = _arm_lanes(cfg, phi)
        lanes.append(_lane(9 + k, entry, w, "line_thin", "curbstone"))
        lanes.append(_lane(13 + k, exit_, w, "line_thin", "curbstone"))
        rules.append(RightOfWay(right_of_way=(1 + 2 * k,), yielding=(9 + k,)))
    lanes.sort(key=lambda lane: lane.id)
    return RoadMap(tuple(lanes), (), tuple(rules), speed_limit_mps=25 * 0.44704, name=NAME)


def route(road_map: RoadMap, entry_arm: int, exit_arm: int) -> ReferencePath:
    """Centerline path from arm ``entry_arm`` to arm ``exit_arm`` (0..3, counter-clockwise)."""
    ids = [9 + entry_arm]
    k = entry_arm
    while True:
        ids.append(2 + 2 * k)
        k = (k + 1) % 4
        if k == exit_arm:
            break
        ids.append(1 + 2 * k)
    ids.append(13 + exit_arm)
    pts = np.concatenate([road_map.lane(ids[0]).centerline]
                         + [road_map.lane(i).centerline[1:] for i in ids[1:]])
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-6])
    return ReferencePath(pts[keep])


def _profile(v_cruise: float, s_total: float, s_yield: float | None, t_yield: float | None,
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


def _track_rows(track_id: int, first_frame: int, path: ReferencePath, s: np.ndarray,
                v: np.ndarray, size: tuple[float, float], noise: np.ndarray) -> pd.DataFrame:
    xy = path.xy(s) + noise
    psi = path.heading(s)
    frames = first_frame + np.arange(len(s))
    return pd.DataFrame({
        "track_id": track_id, "frame_id": frames, "timestamp_ms": frames * 100,
        "agent_type": "car", "x": xy[:, 0], "y": xy[:, 1], "vx": v * np.cos(psi),
        "vy": v * np.sin(psi), "psi_rad": psi, "length": size[0], "width": size[1]})


@dataclass(frozen=True)
class SyntheticScene:
    road_map: RoadMap
    frame: pd.DataFrame  # the track CSV's rows, columns COLUMNS

    def write(self, root: str | Path) -> Path:
        """Writes the release layout under ``root``; returns the track file's path."""
        root = Path(root)
        csv = root / "recorded_trackfiles" / NAME / "vehicle_tracks_000.csv"
        write_atomic(csv, lambda tmp: self.frame.to_csv(tmp, index=False,
                                                        float_format="%.3f"))
        write_osm(self.road_map, root / "maps" / f"{NAME}.osm")
        return csv

    def tracks(self) -> TrackTable:
        """The tracks, validated exactly as a loaded CSV would be."""
        return table_from_frame(self.frame, f"{NAME}/vehicle_tracks_000")


def generate(rng: np.random.Generator, config: SyntheticConfig | None = None) -> SyntheticScene:
    """One random scene: circulating vehicle id 1 (arm 3 -> 1), entering id 2 (0 -> 2)."""
    cfg = config or SyntheticConfig()
    road_map = build_map(cfg)
    circ, ent = route(road_map, 3, 1), route(road_map, 0, 2)
    merge_xy = CENTER + cfg.ring_radius_m * _unit(np.radians(cfg.junction_deg))
    s_merge_c = float(circ.project(merge_xy)[0])
    s_merge_e = float(ent.project(merge_xy)[0])
    v_c = rng.uniform(*cfg.circulating_speed_mps)
    v_e = rng.uniform(*cfg.entering_speed_mps)
    gap = rng.uniform(*cfg.gap_s)
    s_c, vc = _profile(v_c, circ.length, None, None, v_c)
    t_c = float(np.interp(s_merge_c, s_c, np.arange(len(s_c)) * FRAME_DT))
    if cfg.entering_style == "go":  # keeps its speed through the merge, yielding to nobody
        first_e = max(0, int(round((t_c + gap - s_merge_e / v_e) / FRAME_DT)))
        s_e, ve = _profile(v_e, ent.length, None, None, v_e)
    else:
        lead_in = 4.0 + s_merge_e / v_e  # entering vehicle's nominal travel time to the merge
        first_e = max(0, int(round((t_c + gap - lead_in) / FRAME_DT)))
        t_e_local = t_c + gap - first_e * FRAME_DT
        s_e, ve = _profile(v_e, ent.length, s_merge_e, t_e_local, 0.4 * v_e)
    noise = cfg.position_noise_m
    rows = pd.concat([
        _track_rows(1, 1, circ, s_c, vc, (4.6, 1.8), rng.normal(0, noise, (len(s_c), 2))),
        _track_rows(2, 1 + first_e, ent, s_e, ve, (4.8, 1.9), rng.normal(0, noise, (len(s_e), 2))),
        *_traffic_rows(cfg, rng, [(1, circ, s_c, vc, (4.6, 1.8)),
                                  (1 + first_e, ent, s_e, ve, (4.8, 1.9))]),
    ], ignore_index=True)[list(COLUMNS)]
    return SyntheticScene(road_map, rows)


def _traffic_rows(cfg: SyntheticConfig, rng: np.random.Generator, pair: list[tuple]):
    """The background vehicles' rows (see the module docstring); ``pair``: ``(first
    frame, path, s, v, size)`` of the circulating and the entering vehicle."""
    out = []
    for k in range(cfg.traffic):
        first, path, s, v, size = pair[k % 2]
        shift = TRAFFIC_SHIFT_FRAMES * (1 + k // 4) * (1 if k % 4 < 2 else -1)
        cut = max(0, 1 - (first + shift))
        if cut >= len(s):
            continue
        out.append(_track_rows(3 + k, first + shift + cut, path, s[cut:], v[cut:], size,
                               rng.normal(0, cfg.position_noise_m, (len(s) - cut, 2))))
    return out
