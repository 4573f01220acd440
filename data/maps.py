"""Lanelet2 maps as plain numpy data.

:func:`load_map` reads an INTERACTION ``.osm`` with the ``lanelet2`` package, projecting
lat/lon with ``UtmProjector(Origin(0, 0))`` so map x/y equal the track files' x/y, and
copies what the project uses into a :class:`RoadMap`: lanelets (bounds, centerline),
every line string with its type/subtype (for plots), right-of-way relations and the
speed limit. :func:`write_osm` writes a :class:`RoadMap` back (the synthetic roundabout
uses it to produce a map in the dataset's own format).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.path import Path as MplPath

from .errors import MapError
from .outputs import write_atomic

MPH = 0.44704
KMH = 1 / 3.6
COVER_MARGIN_M = 50.0  # tracks may start or end a little off the mapped lanes
COVER_SHARE = 0.5  # ... but most of them lie on the map
# ... and on its lanelets: a file's own map puts 97.5-100% of its vehicle positions on
# them (every file of the four scenarios here), another scene's map in the same local
# frame up to about 70%; below half, the map is not the file's (kept low, so that a
# layout with more driving off its mapped lanes is not refused)
LANE_SHARE = 0.5
LANE_SAMPLE = 50_000  # positions tested at most (evenly strided)


@dataclass(frozen=True)
class Lane:
    """One lanelet: ``left [n, 2]``, ``right [m, 2]``, ``centerline [k, 2]`` in travel
    direction; ``left_type``/``right_type`` are the bounds' line types."""

    id: int
    left: np.ndarray
    right: np.ndarray
    centerline: np.ndarray
    left_type: str = "line_thin"
    right_type: str = "line_thin"

    @property
    def polygon(self) -> np.ndarray:
        """Closed outline ``[n + m, 2]``: left bound forward, right bound backward."""
        return np.concatenate([self.left, self.right[::-1]])


@dataclass(frozen=True)
class MapLine:
    """A line string ``points [n, 2]`` with its Lanelet2 ``type`` and ``subtype``."""

    id: int
    type: str
    subtype: str
    points: np.ndarray


@dataclass(frozen=True)
class RightOfWay:
    """Lanelets with right of way and the lanelets that yield to them."""

    right_of_way: tuple[int, ...]
    yielding: tuple[int, ...]


@dataclass(frozen=True)
class AllWayStop:
    """An all-way stop: its lanelets and, for each, the stop line ``[m, 2]`` it ends at."""

    lanelets: tuple[int, ...]
    lines: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class RoadMap:
    """A lane-level map in world x/y (metres)."""

    lanes: tuple[Lane, ...]
    lines: tuple[MapLine, ...] = ()
    rules: tuple[RightOfWay, ...] = ()
    speed_limit_mps: float | None = None
    name: str = ""
    stops: tuple[AllWayStop, ...] = ()
    _paths: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.lanes:
            raise MapError(f"map {self.name or '(unnamed)'} has no lanelets")

    def lane(self, lane_id: int) -> Lane:
        for lane in self.lanes:
            if lane.id == lane_id:
                return lane
        raise KeyError(f"no lanelet {lane_id}")

    @property
    def yielding_ids(self) -> frozenset[int]:
        return frozenset(i for r in self.rules for i in r.yielding)

    def _mpl(self, lane: Lane) -> MplPath:
        if lane.id not in self._paths:
            self._paths[lane.id] = MplPath(lane.polygon)
        return self._paths[lane.id]

    def lanes_at(self, xy: np.ndarray) -> np.ndarray:
        """Boolean ``[n_points, n_lanes]``: which lanelet polygons contain each point."""
        pts = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        return np.stack([self._mpl(lane).contains_points(pts) for lane in self.lanes], axis=1)

    def drivable(self, xy: np.ndarray) -> np.ndarray:
        """Whether each point ``[n, 2]`` lies on some lanelet (the drivable area)."""
        return self.lanes_at(xy).any(axis=1)

    def bounds(self) -> tuple[float, float, float, float]:
        pts = np.concatenate([lane.polygon for lane in self.lanes])
        return (float(pts[:, 0].min()), float(pts[:, 0].max()),
                float(pts[:, 1].min()), float(pts[:, 1].max()))


def parse_speed_limit(sign: str) -> float | None:
    """``'25mph'`` / ``'50kmh'`` -> m/s; ``None`` if the text is not a speed."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*(mph|kmh|km/h|kph)\s*", sign.lower())
    if not m:
        return None
    return float(m.group(1)) * (MPH if m.group(2) == "mph" else KMH)


def _xy(ls) -> np.ndarray:
    return np.array([[p.x, p.y] for p in ls], dtype=np.float64).reshape(-1, 2)


def _attr(obj, key: str, default: str = "") -> str:
    return obj.attributes[key] if key in obj.attributes else default


def _check_nodes(path: Path) -> None:
    """Every ``<node>`` of the ``.osm`` has a numeric, finite ``lat`` in [-90, 90] and
    ``lon`` in [-180, 180] (lanelet2 reads a bad one as 0 and goes on), and no two
    elements of a kind share an id (lanelet2 keeps one of them, silently)."""
    import xml.etree.ElementTree as ET
    seen = {"node": set(), "way": set(), "relation": set()}
    try:
        for _, el in ET.iterparse(path):
            if el.tag in seen:
                key = el.attrib.get("id")
                if key in seen[el.tag]:
                    raise MapError(f"{path}: two {el.tag}s have id {key}")
                seen[el.tag].add(key)
            if el.tag == "node":
                _check_node(path, el.attrib)
            el.clear()
    except ET.ParseError as e:
        raise MapError(f"{path}: not well-formed XML ({e})") from None


def _check_node(path: Path, attrib: dict) -> None:
    for key, bound in (("lat", 90.0), ("lon", 180.0)):
        text = attrib.get(key)
        try:
            value = float(text)
        except (TypeError, ValueError):
            value = float("nan")
        if not abs(value) <= bound:
            raise MapError(f"{path}: node {attrib.get('id', '?')} has {key}={text!r} "
                           f"(a number in [-{bound:g}, {bound:g}] is needed)")


def load_map(path: str | Path) -> RoadMap:
    """Loads a Lanelet2 ``.osm`` (lat/lon around origin (0, 0)) as a :class:`RoadMap`."""
    import lanelet2
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector

    path = Path(path)
    if not path.is_file():
        raise MapError(f"map file {path} not found")
    _check_nodes(path)
    try:
        lmap, errors = lanelet2.io.loadRobust(str(path), UtmProjector(Origin(0, 0)))
    except Exception as e:  # lanelet2 raises its own C++ exception types
        raise MapError(f"{path}: cannot be read as a Lanelet2 map ({e})") from None
    lanes = tuple(Lane(ll.id, _xy(ll.leftBound), _xy(ll.rightBound), _xy(ll.centerline),
                       _attr(ll.leftBound, "type"), _attr(ll.rightBound, "type"))
                  for ll in lmap.laneletLayer)
    lines = tuple(MapLine(ls.id, _attr(ls, "type"), _attr(ls, "subtype"), _xy(ls))
                  for ls in lmap.lineStringLayer)
    rules, stops, limit = [], [], None
    for re_ in lmap.regulatoryElementLayer:
        if hasattr(re_, "yieldLanelets"):
            rules.append(RightOfWay(tuple(x.id for x in re_.rightOfWayLanelets()),
                                    tuple(x.id for x in re_.yieldLanelets())))
        elif hasattr(re_, "stopLines") and hasattr(re_, "lanelets"):
            pairs = [(ll.id, _xy(line)) for ll, line in zip(re_.lanelets(), re_.stopLines())
                     if len(line) >= 2]
            if pairs:
                stops.append(AllWayStop(tuple(p[0] for p in pairs), tuple(p[1] for p in pairs)))
        sign = _attr(re_, "sign_type")
        if _attr(re_, "subtype") == "speed_limit" and sign:
            limit = parse_speed_limit(sign) or limit
    if not lanes:
        raise MapError(f"{path}: no lanelets ({len(errors)} load errors)")
    for lane in lanes:
        for side, pts in (("left bound", lane.left), ("right bound", lane.right),
                          ("centerline", lane.centerline)):
            if len(pts) < 2 or not np.all(np.isfinite(pts)):
                first = f"; first: {str(errors[0]).splitlines()[0][:120]}" if errors else ""
                raise MapError(f"{path}: lanelet {lane.id} has a {side} of {len(pts)} "
                               f"usable points ({len(errors)} load errors{first})")
    return RoadMap(lanes, lines, tuple(rules), limit, name=path.stem, stops=tuple(stops))


def check_covers(road_map: RoadMap, xy: np.ndarray, source: str,
                 margin_m: float = COVER_MARGIN_M, share: float = COVER_SHARE) -> None:
    """Refuses a map that is not the tracks' map: fewer than ``share`` of the positions
    ``xy [n, 2]`` lie within ``margin_m`` of the map's bounding box."""
    x0, x1, y0, y1 = road_map.bounds()
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    inside = ((pts[:, 0] >= x0 - margin_m) & (pts[:, 0] <= x1 + margin_m)
              & (pts[:, 1] >= y0 - margin_m) & (pts[:, 1] <= y1 + margin_m))
    if len(pts) and inside.mean() < share:
        raise MapError(f"map {road_map.name} does not cover {source}: "
                       f"{100 * inside.mean():.0f}% of its positions lie within "
                       f"{margin_m:g} m of the map (x {x0:.0f}..{x1:.0f}, y {y0:.0f}..{y1:.0f})")
    on = lane_share(road_map, pts)
    if len(pts) and on < LANE_SHARE:
        raise MapError(f"map {road_map.name} does not fit {source}: {100 * on:.0f}% of its "
                       f"positions lie on the map's lanelets (at least "
                       f"{100 * LANE_SHARE:.0f}% for the file's own map)")


def lane_share(road_map: RoadMap, xy: np.ndarray) -> float:
    """The share of the positions ``xy [n, 2]`` (at most :data:`LANE_SAMPLE` of them,
    evenly strided) on the map's lanelets (:meth:`RoadMap.drivable`)."""
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    pts = pts[::max(1, len(pts) // LANE_SAMPLE)]
    return float(road_map.drivable(pts).mean()) if len(pts) else 1.0


def write_osm(road_map: RoadMap, path: str | Path) -> None:
    """Writes ``road_map`` as a Lanelet2 ``.osm`` (lat/lon, origin (0, 0)).

    Ids are drawn afresh from lanelet2's id counter (so they never collide); geometry,
    line types and right-of-way relations are kept.
    """
    import lanelet2
    from lanelet2.core import (AttributeMap, Lanelet, LaneletMap, LineString3d, Point3d,
                               getId)
    from lanelet2.core import RightOfWay as LlRightOfWay
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector

    def line(points, kind):
        pts = [Point3d(getId(), float(x), float(y), 0.0) for x, y in points]
        return LineString3d(getId(), pts, AttributeMap({"type": kind}))

    lmap, made = LaneletMap(), {}
    for lane in road_map.lanes:
        ll = Lanelet(getId(), line(lane.left, lane.left_type), line(lane.right, lane.right_type),
                     AttributeMap({"type": "lanelet", "subtype": "road", "one_way": "yes"}))
        made[lane.id] = ll
    for rule in road_map.rules:
        reg = LlRightOfWay(getId(), AttributeMap({"type": "regulatory_element",
                                                  "subtype": "right_of_way"}),
                           [made[i] for i in rule.right_of_way], [made[i] for i in rule.yielding])
        for i in rule.yielding:
            made[i].addRegulatoryElement(reg)
    for ll in made.values():
        lmap.add(ll)
    write_atomic(path, lambda tmp: lanelet2.io.write(str(tmp), lmap,
                                                     UtmProjector(Origin(0, 0))))
