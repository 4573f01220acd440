"""A synthetic junction: a major road crossed by a minor one that yields.

The junctions of the synthetic family (:mod:`data.synth_layouts`), beside its
roundabouts (:mod:`data.synthetic`); the same types and release layout. Geometry: centre
(1000, 1000); the major road along 0 / 180 deg, the minor road at ``crossing_deg`` /
``crossing_deg + 180`` to it; one lane each way (right-hand traffic), ``arm_length_m``
long, up to the box, whose edge is where a lane leaves the other road's pavement (plus
1 m). Lanelet ids, arms k = 0 .. 3 at 0, crossing, 180, 180 + crossing deg: the inbound
lanes 1 .. 4, the outbound lanes 5 .. 8, the straight lanes across the box 9 .. 12 (from
arm k's inbound lane to arm k + 2's outbound one) and 13, the right turn from the minor
arm 3 onto the major arm 0. The minor road's inbound and box lanes yield (a right-of-way
regulatory element) to the major road's box lanes.

Traffic: vehicle 1 on the major road from arm 2 to arm 0 at a speed drawn from
``major_speed_mps``; vehicle 2 from the minor arm 3, ``movement`` ``straight`` (across
to arm 1: a crossing) or ``right`` (onto arm 0 behind vehicle 1: a merge), reaching the
conflict point ``gap_s`` after vehicle 1 (:func:`data.synth_common.pair_drive`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .errors import require_positive
from .maps import RightOfWay, RoadMap
from .refpath import ReferencePath
from .synth_common import CENTER, SyntheticScene, bezier, chain, drive_rows, lane, \
    pair_drive, require_ranges, unit
from .tracks import COLUMNS

MOVEMENTS = ("straight", "right")


@dataclass(frozen=True)
class JunctionConfig:
    crossing_deg: float = 90.0
    lane_width_m: float = 3.5
    arm_length_m: float = 70.0
    major_speed_mps: tuple[float, float] = (8.0, 10.0)
    minor_speed_mps: tuple[float, float] = (6.0, 8.0)
    gap_s: tuple[float, float] = (1.5, 2.5)
    movement: str = "straight"
    position_noise_m: float = 0.0

    def __post_init__(self) -> None:
        require_positive(self, ("lane_width_m", "arm_length_m"), ValueError)
        if not 30 <= self.crossing_deg <= 150:
            raise ValueError("JunctionConfig.crossing_deg must be 30 to 150")
        require_ranges(self, ("major_speed_mps", "minor_speed_mps", "gap_s"))
        if self.movement not in MOVEMENTS:
            raise ValueError(f"JunctionConfig.movement must be one of {', '.join(MOVEMENTS)}")
        if self.position_noise_m < 0:
            raise ValueError("JunctionConfig.position_noise_m must be >= 0")

    def box_m(self) -> float:
        """The box's half size along each road (m): where a lane's centre leaves the
        other road's pavement, plus 1 m."""
        th, w = np.radians(self.crossing_deg), self.lane_width_m
        return float((w + 0.5 * w * abs(np.cos(th))) / np.sin(th) + 1.0)

    def angles_rad(self) -> tuple[float, ...]:
        th = np.radians(self.crossing_deg)
        return (0.0, th, np.pi, np.pi + th)


def _line(phi: float, side: float, t0: float, t1: float, w: float) -> np.ndarray:
    """``[N, 2]``: along the arm at ``phi`` from ``t0`` to ``t1`` m from the centre,
    ``side * w / 2`` to the left of the outward direction, about 1 m apart."""
    t = np.linspace(t0, t1, max(2, int(abs(t1 - t0)) + 1))[:, None]
    return CENTER + t * unit(phi) + side * 0.5 * w * unit(phi + np.pi / 2)


def build_map(cfg: JunctionConfig, name: str) -> RoadMap:
    """The junction's 13 lanelets and its one right-of-way element (the module docstring)."""
    w, b, far = cfg.lane_width_m, cfg.box_m(), cfg.box_m() + cfg.arm_length_m
    phis, lanes = cfg.angles_rad(), []
    for k, phi in enumerate(phis):
        lanes.append(lane(1 + k, _line(phi, 1, far, b, w), w, "line_thin", "curbstone"))
        lanes.append(lane(5 + k, _line(phi, -1, b, far, w), w, "line_thin", "curbstone"))
        lanes.append(lane(9 + k, _line(phi, 1, b, -b, w), w, "virtual", "virtual"))
    start, end = _line(phis[3], 1, b, b, w)[0], _line(phis[0], -1, b, b, w)[0]
    d_in, d_out, k = -unit(phis[3]), unit(phis[0]), 0.55 * np.linalg.norm(end - start)
    lanes.append(lane(13, bezier(start, start + k * d_in, end - k * d_out, end), w,
                      "virtual", "virtual"))
    lanes.sort(key=lambda la: la.id)
    rule = RightOfWay(right_of_way=(9, 11), yielding=(2, 4, 10, 12, 13))
    return RoadMap(tuple(lanes), (), (rule,), speed_limit_mps=25 * 0.44704, name=name)


def routes(road_map: RoadMap, movement: str) -> tuple[ReferencePath, ReferencePath]:
    """The major vehicle's path (arm 2 -> 0) and the minor one's (arm 3 -> 1 straight,
    or 3 -> 0 turning right)."""
    minor = [4, 12, 6] if movement == "straight" else [4, 13, 5]
    return chain(road_map, [3, 11, 5]), chain(road_map, minor)


def _conflict(road_map: RoadMap, cfg: JunctionConfig) -> np.ndarray:
    """Where the minor path meets the major one: the crossing of the two box lanes, or
    the right turn's end (the merge)."""
    if cfg.movement == "right":
        return road_map.lane(13).centerline[-1]
    a, b = road_map.lane(11).centerline[[0, -1]], road_map.lane(12).centerline[[0, -1]]
    da, db = a[1] - a[0], b[1] - b[0]
    t = np.linalg.solve(np.stack([da, -db], 1), b[0] - a[0])[0]
    return a[0] + t * da


def generate(rng: np.random.Generator, config: JunctionConfig, name: str) -> SyntheticScene:
    """One random scene: major vehicle id 1, minor vehicle id 2 (values drawn in the
    order major speed, minor speed, gap, then the position noise)."""
    road_map = build_map(config, name)
    v1 = rng.uniform(*config.major_speed_mps)
    v2 = rng.uniform(*config.minor_speed_mps)
    gap = rng.uniform(*config.gap_s)
    drive = pair_drive(routes(road_map, config.movement), _conflict(road_map, config),
                       (v1, v2), gap, "yield")
    rows = pd.concat(drive_rows(drive, rng, config.position_noise_m),
                     ignore_index=True)[list(COLUMNS)]
    return SyntheticScene(road_map, rows, name)
