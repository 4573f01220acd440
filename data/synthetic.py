"""A synthetic single-lane roundabout with one circulating and one entering vehicle.

The embedded default scene (``phmcts demo``) and the fixture for tests that must run
without the dataset; with other radii, arm counts and arm angles, layouts of the
synthetic family (:mod:`data.synth_layouts`). It produces the same types as the real
loaders (a :class:`~data.maps.RoadMap` and a :class:`~data.tracks.TrackTable`) and can
write them in the release layout (``maps/<name>.osm`` +
``recorded_trackfiles/<name>/vehicle_tracks_000.csv``) so that every loader is
exercised on it.

Geometry: centre (1000, 1000) (the dataset's coordinate range), ring centerline radius
``ring_radius_m``, counter-clockwise (right-hand) traffic, ``arms`` arms, evenly spaced
from 0 deg unless ``arm_angles_deg`` places them (the default: four at 0/90/180/270 deg).
Each arm has an entry lanelet joining the ring ``junction_deg`` after the arm at
``entry_angle_deg`` to it (so a vehicle waiting at the entry stays clear of the ring) and
an exit lanelet leaving ``junction_deg`` before it at the same angle; every entry lanelet yields
(a right-of-way regulatory element) to the ring lanelet it joins. Lanelet ids, with n
arms: ring sections 1 .. 2n (the odd ones about an arm), entries 2n + 1 .. 3n, exits
3n + 1 .. 4n.

Traffic: the circulating vehicle enters at the last arm and leaves at arm 1 (90 deg by
default); the entering vehicle comes in at arm 0, yields, and merges behind it ``gap_s``
seconds later, leaving at arm 2 (``entering_style="go"``: it does not yield, see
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

import numpy as np
import pandas as pd

from .errors import require_positive
from .maps import RightOfWay, RoadMap
from .refpath import ReferencePath
from .synth_common import (CENTER, SyntheticScene, arc, bezier, chain, drive_rows, lane,
                           pair_drive, require_ranges, track_rows, unit)
from .tracks import COLUMNS

__all__ = ["CENTER", "ENTERING_STYLES", "NAME", "SyntheticConfig", "SyntheticScene",
           "build_map", "generate", "route"]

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
    arms: int = 4
    arm_angles_deg: tuple[float, ...] | None = None  # None: evenly spaced from 0 deg

    def __post_init__(self) -> None:
        require_positive(self, ("ring_radius_m", "lane_width_m", "arm_length_m",
                                "junction_deg"), ValueError)
        require_ranges(self, ("circulating_speed_mps", "entering_speed_mps", "gap_s"))
        if self.position_noise_m < 0:
            raise ValueError("SyntheticConfig.position_noise_m must be >= 0")
        if not 0 <= self.traffic <= 50:
            raise ValueError("SyntheticConfig.traffic must be 0 to 50 vehicles")
        if self.entering_style not in ENTERING_STYLES:
            raise ValueError(f"SyntheticConfig.entering_style must be one of "
                             f"{', '.join(ENTERING_STYLES)}")
        if not 3 <= self.arms <= 8:
            raise ValueError("SyntheticConfig.arms must be 3 to 8")
        a = np.asarray(self.angles_rad())
        gaps = np.diff(np.append(a, a[0] + 2 * np.pi))
        if len(a) != self.arms or a[0] != 0 or np.any(gaps <= 2 * np.radians(
                self.junction_deg) + 0.05):
            raise ValueError("SyntheticConfig.arm_angles_deg: one angle an arm, from 0, "
                             "increasing, each two more than 2 x junction_deg apart")

    def angles_rad(self) -> tuple[float, ...]:
        """The arms' angles (rad) about the centre, counter-clockwise from arm 0."""
        if self.arm_angles_deg is None:
            return tuple(k * (2 * np.pi / self.arms) for k in range(self.arms))
        return tuple(float(np.radians(d)) for d in self.arm_angles_deg)


def _arm_lanes(cfg: SyntheticConfig, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit centerlines of the arm at angle ``phi`` (rad)."""
    r, w, j = cfg.ring_radius_m, cfg.lane_width_m, np.radians(cfg.junction_deg)
    radial, tangent = unit(phi), unit(phi + np.pi / 2)
    far, near = r + cfg.arm_length_m, r + 2.0 * w
    entry_far, entry_near = CENTER + far * radial + 0.5 * w * tangent, \
        CENTER + near * radial + 0.5 * w * tangent
    merge = CENTER + r * unit(phi + j)
    k = 0.45 * np.linalg.norm(merge - entry_near)
    a = np.radians(cfg.entry_angle_deg)
    arrive = unit(phi + j + np.pi / 2 - a)  # the ring's direction turned outwards by a
    entry = np.concatenate([
        np.linspace(entry_far, entry_near, 20)[:-1],
        bezier(entry_near, entry_near - k * radial, merge - k * arrive, merge)])
    diverge = CENTER + r * unit(phi - j)
    leave = unit(phi - j + np.pi / 2 - a)
    exit_near, exit_far = CENTER + near * radial - 0.5 * w * tangent, \
        CENTER + far * radial - 0.5 * w * tangent
    exit_ = np.concatenate([
        bezier(diverge, diverge + k * leave, exit_near - k * radial, exit_near),
        np.linspace(exit_near, exit_far, 20)[1:]])
    return entry, exit_


def build_map(cfg: SyntheticConfig, name: str = NAME) -> RoadMap:
    """The roundabout's lanelets: 2n ring sections, n entries, n exits (ids 1 .. 4n)."""
    r, w, j, n = cfg.ring_radius_m, cfg.lane_width_m, np.radians(cfg.junction_deg), cfg.arms
    phis = cfg.angles_rad()
    lanes, rules = [], []
    for k, phi in enumerate(phis):
        nxt = phis[k + 1] if k + 1 < n else 2 * np.pi
        junction = arc(r, phi - j, phi + j)
        between = arc(r, phi + j, nxt - j)
        lanes.append(lane(1 + 2 * k, junction, w, "curbstone", "virtual"))
        lanes.append(lane(2 + 2 * k, between, w, "curbstone", "curbstone"))
        entry, exit_ = _arm_lanes(cfg, phi)
        lanes.append(lane(2 * n + 1 + k, entry, w, "line_thin", "curbstone"))
        lanes.append(lane(3 * n + 1 + k, exit_, w, "line_thin", "curbstone"))
        rules.append(RightOfWay(right_of_way=(1 + 2 * k,), yielding=(2 * n + 1 + k,)))
    lanes.sort(key=lambda la: la.id)
    return RoadMap(tuple(lanes), (), tuple(rules), speed_limit_mps=25 * 0.44704, name=name)


def route(road_map: RoadMap, entry_arm: int, exit_arm: int) -> ReferencePath:
    """Centerline path from arm ``entry_arm`` to arm ``exit_arm`` (0 .. n - 1,
    counter-clockwise; n, the arms, from the map's 4n lanelets)."""
    n = len(road_map.lanes) // 4
    ids = [2 * n + 1 + entry_arm]
    k = entry_arm
    while True:
        ids.append(2 + 2 * k)
        k = (k + 1) % n
        if k == exit_arm:
            break
        ids.append(1 + 2 * k)
    ids.append(3 * n + 1 + exit_arm)
    return chain(road_map, ids)


def generate(rng: np.random.Generator, config: SyntheticConfig | None = None,
             name: str = NAME) -> SyntheticScene:
    """One random scene: circulating vehicle id 1 (the last arm -> arm 1), entering id 2
    (arm 0 -> arm 2)."""
    cfg = config or SyntheticConfig()
    road_map = build_map(cfg, name)
    circ, ent = route(road_map, cfg.arms - 1, 1), route(road_map, 0, 2)
    merge_xy = CENTER + cfg.ring_radius_m * unit(np.radians(cfg.junction_deg))
    v_c = rng.uniform(*cfg.circulating_speed_mps)
    v_e = rng.uniform(*cfg.entering_speed_mps)
    gap = rng.uniform(*cfg.gap_s)
    drive = pair_drive((circ, ent), merge_xy, (v_c, v_e), gap, cfg.entering_style)
    rows = pd.concat([*drive_rows(drive, rng, cfg.position_noise_m),
                      *_traffic_rows(cfg, rng, drive)], ignore_index=True)[list(COLUMNS)]
    return SyntheticScene(road_map, rows, name)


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
        out.append(track_rows(3 + k, first + shift + cut, path, s[cut:], v[cut:], size,
                              rng.normal(0, cfg.position_noise_m, (len(s) - cut, 2))))
    return out
