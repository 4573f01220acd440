"""A mined pair turned into what the planner and plots consume.

Each agent gets a reference path (``path_source``): ``"recorded"`` — its own smoothed
recorded path (the route the driver took, with no speed information), ``"map"`` — the
chain of Lanelet2 centerlines that route follows, or ``"auto"`` — the map chain where the
map allows it (the whole route matches connected lanelets), else the recorded path.
Longitudinal states ``(s, v)`` are the recorded states projected onto that path (paper
Sec. VI); ``s`` is measured from the path's start.

A scene also carries its **traffic**: every other vehicle of the file (and case)
recorded at some frame of the ``traffic_frames`` after the start frame (default
:data:`TRAFFIC_FRAMES`, an 8 s closed loop plus the planner's 2.5 s horizon; see
:mod:`data.traffic`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import DataError
from .mapmatch import centerline_path
from .maps import RoadMap
from .mining import InteractionPair, MiningConfig
from .refpath import ReferencePath, longitudinal_states, path_from_positions
from .rules import owed_stop_s, speed_limit_mps, stop_line_before
from .tracks import FRAME_DT, Track, TrackTable
from .traffic import traffic_tracks

PATH_SOURCES = ("recorded", "map", "auto")
TRAFFIC_FRAMES = 105  # 10.5 s: an 8 s loop and a 2.5 s horizon
STOP_LOOKBACK_M = MiningConfig().yield_lookback_m  # where the rules look for the line


@dataclass(frozen=True)
class AgentScene:
    """One vehicle at the start frame.

    ``history [H, 2]`` are the positions of the start frame's history (oldest first, the
    start frame last), ``future [F, 2]`` the recorded positions after it, ``s [n]``/``v [n]``
    the longitudinal states of the whole recording along ``path``, ``start`` the index of
    the start frame in them, ``stop_s`` the stop it owes at the start frame (an all-way
    stop's line before ``s_ip``, :func:`data.rules.owed_stop_s`; None: none).
    """

    track: Track
    path: ReferencePath
    path_source: str
    s: np.ndarray
    v: np.ndarray
    start: int
    s_ip: float
    history: np.ndarray
    future: np.ndarray
    stop_s: float | None = None

    @property
    def s0(self) -> float:
        return float(self.s[self.start])

    @property
    def v0(self) -> float:
        return float(self.v[self.start])

    @property
    def length(self) -> float:
        return self.track.length

    @property
    def width(self) -> float:
        return self.track.width


@dataclass(frozen=True)
class Scene:
    pair: InteractionPair
    ego: AgentScene
    opponent: AgentScene
    road_map: RoadMap | None
    speed_limit_mps: float
    dt: float = FRAME_DT
    traffic: tuple[Track, ...] = ()

    @property
    def interaction_point(self) -> np.ndarray:
        return np.asarray(self.pair.interaction_point)


def _path(track: Track, road_map: RoadMap | None, source: str) -> tuple[ReferencePath, str]:
    recorded = path_from_positions(track.xy)
    if source == "recorded" or road_map is None:
        if source == "map":
            raise DataError("path_source 'map' needs a map")
        return recorded, "recorded"
    matched = centerline_path(road_map, recorded)
    if matched is None:
        if source == "map":
            raise DataError(f"track {track.track_id}'s route does not follow connected "
                            "lanelets of the map")
        return recorded, "recorded"
    return matched[0], "map"


def _agent(track: Track, frame: int, ip: np.ndarray, ahead_m: float,
           road_map: RoadMap | None, *, source: str, history_frames: int,
           future_frames: int | None, arrival_frame: int | None = None) -> AgentScene:
    """``ahead_m``: roughly how far ahead of ``frame`` the vehicle meets ``ip`` (or
    ``arrival_frame``: the frame at which it does), the hint for its projection."""
    path, used = _path(track, road_map, source)
    s, v = longitudinal_states(path, track.xy, track.vxy)
    i = track.index(frame)
    hint = float(s[i]) + ahead_m if arrival_frame is None else \
        float(s[min(i + arrival_frame - frame, len(s) - 1)])
    s_ip = float(path.project(ip, s_hint=hint, window_m=5.0)[0])
    stop = len(track.frames) if future_frames is None else min(len(track.frames),
                                                              i + 1 + future_frames)
    return AgentScene(track, path, used, s, v, i, s_ip,
                      track.xy[max(0, i - history_frames):i + 1].copy(),
                      track.xy[i + 1:stop].copy(), _owed_stop(path, s, v, i, s_ip, track,
                                                             road_map))


def _owed_stop(path, s, v, start: int, s_ip: float, track: Track,
               road_map: RoadMap | None) -> float | None:
    """The stop the vehicle owes at the start frame (:func:`data.rules.owed_stop_s`) at
    the last all-way-stop line of its path in the ``STOP_LOOKBACK_M`` before ``s_ip``."""
    line = stop_line_before(path, s_ip, road_map, STOP_LOOKBACK_M)
    return None if line is None else owed_stop_s(line, s, v, start, track.length)


def build_scene(table: TrackTable, pair: InteractionPair, road_map: RoadMap | None = None,
                path_source: str = "recorded", history_frames: int = 10,
                future_frames: int | None = None,
                traffic_frames: int = TRAFFIC_FRAMES) -> Scene:
    """The :class:`Scene` of ``pair`` from the file's tracks (and map)."""
    if path_source not in PATH_SOURCES:
        raise DataError(f"unknown path source {path_source!r} (choose from "
                        f"{', '.join(PATH_SOURCES)})")
    ip = np.asarray(pair.interaction_point)
    agents = [_agent(table.by_id(i, pair.case_id), pair.frame, ip, ahead, road_map,
                     source=path_source, history_frames=history_frames,
                     future_frames=future_frames)
              for i, ahead in ((pair.ego_id, pair.ego_distance_m),
                               (pair.opponent_id, pair.opponent_distance_m))]
    traffic = traffic_tracks(table, (pair.ego_id, pair.opponent_id), pair.frame,
                             traffic_frames, pair.case_id)
    return Scene(pair, agents[0], agents[1], road_map, speed_limit_mps(road_map),
                 traffic=traffic)


@dataclass(frozen=True)
class GroupScene:
    """A mined group (:class:`data.groups.Group`) as the planner consumes it: its agents
    in right-of-way order (each ``s_ip`` at its first interaction point among the
    group's links), the map and the traffic (everyone else)."""

    group: object
    agents: tuple[AgentScene, ...]
    road_map: RoadMap | None
    speed_limit_mps: float
    dt: float = FRAME_DT
    traffic: tuple[Track, ...] = ()


def build_group_scene(table: TrackTable, group, pairs, road_map: RoadMap | None = None,
                      path_source: str = "recorded",
                      traffic_frames: int = TRAFFIC_FRAMES) -> GroupScene:
    """The :class:`GroupScene` of ``group``; ``pairs``: the file's mined pairs (its
    links are among them)."""
    if path_source not in PATH_SOURCES:
        raise DataError(f"unknown path source {path_source!r}")
    ids = set(group.agent_ids)
    links = [p for p in pairs if p.case_id == group.case_id
             and {p.ego_id, p.opponent_id} <= ids]
    agents = []
    for vid in group.agent_ids:
        mine = [(p.frame + round((p.ego_time_s if p.ego_id == vid else p.opponent_time_s)
                                 / FRAME_DT), p) for p in links if vid in (p.ego_id, p.opponent_id)]
        arrival, link = min(mine, key=lambda x: x[0])
        agents.append(_agent(table.by_id(vid, group.case_id), group.frame,
                             np.asarray(link.interaction_point), 0.0, road_map,
                             source=path_source, history_frames=10, future_frames=None,
                             arrival_frame=arrival))
    traffic = traffic_tracks(table, group.agent_ids, group.frame, traffic_frames,
                             group.case_id)
    return GroupScene(group, tuple(agents), road_map, speed_limit_mps(road_map),
                      traffic=traffic)
