"""Mining two-vehicle interaction scenes from a track file.

For every pair of vehicles of one file (one case, for v1.2 files) that are recorded
together long enough:

1. **Conflict.** Each vehicle's path is its smoothed recorded path (every 0.5 m). The
   paths conflict where they come within ``conflict_distance_m`` of each other after at
   least ``min_approach_m`` of separate approach on *both* paths (so a vehicle following
   another in its lane, or two vehicles that leave one lane in different directions, is
   no conflict). The **interaction point** is the midpoint between the point of the first
   close stretch of vehicle A's path that is nearest to B's path (searched over the
   stretch's first ``ip_search_m``) and its projection on B's path. The conflict is a
   ``merge`` when the paths stay within ``conflict_distance_m`` for the ``merge_length_m``
   after the interaction point, else a ``cross``. Two paths that share a lane from the
   start instead (no separate approach on one of them) conflict where the lane's
   sharing ends (:mod:`data.lanes`).
2. **Timing.** Each vehicle's arrival is the first frame at which its arc length along its
   path reaches the interaction point. The pair interacts when the arrivals are at most
   ``max_arrival_gap_s`` apart.
3. **Start frame.** The latest frame at least ``horizon_s`` before the first arrival at
   which both vehicles have ``history_s`` of history (the start frame and the
   ``history_s / 0.1`` frames before it) and are observed until the horizon's end.
4. **Right of way**, from what is known at the start frame (:mod:`data.rules`): the
   map's right of way (``rule = "map"``: exactly one of the two paths yields in the
   ``yield_lookback_m`` before the interaction point, or only one still has an all-way
   stop's line before it), else the all-way stop's order of arrival at the stop lines
   (``"stop"``), else the earlier free-drive arrival at the interaction point
   (``"free"``). Never the order in which the two then passed.
   A pair that shares a lane (:mod:`data.lanes`: ``diverge``, ``follow``) is led by
   the one ahead in it (``"lane"``).
5. **Roles.** The ego is the leader by default (the paper's convention; ``ego="follower"``
   swaps them).

Pairs come out sorted by (file, case, start frame, ego id, opponent id).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np
from scipy.spatial import cKDTree

from . import rules
from .errors import DataError, require_positive
from .lanes import SHARED_KINDS, shared_lane
from .mapmatch import lanes_before
from .maps import RoadMap
from .refpath import ReferencePath, longitudinal_states, path_from_positions
from .tracks import FRAME_DT, Track, TrackTable


KINDS = ("cross", "merge") + SHARED_KINDS
ORDER_OPEN = ("cross", "merge")  # the conflicts whose order the drivers decide


@dataclass(frozen=True)
class MiningConfig:
    """Thresholds of the scene miner (see the module docstring)."""

    history_s: float = 1.0
    horizon_s: float = 2.5
    conflict_distance_m: float = 1.0
    min_approach_m: float = 5.0
    ip_search_m: float = 3.0
    merge_length_m: float = 8.0
    max_arrival_gap_s: float = 4.0
    min_path_length_m: float = 10.0
    yield_lookback_m: float = 20.0
    ego: str = "leader"
    kinds: tuple[str, ...] = KINDS

    def __post_init__(self) -> None:
        require_positive(self, [f.name for f in fields(self) if f.name not in ("ego", "kinds")])
        if self.ego not in ("leader", "follower"):
            raise DataError(f"MiningConfig.ego must be 'leader' or 'follower', got {self.ego!r}")
        if not self.kinds or not set(self.kinds) <= set(KINDS):
            raise DataError(f"MiningConfig.kinds must be some of {', '.join(KINDS)}, "
                            f"got {self.kinds!r}")

    @property
    def history_frames(self) -> int:
        return int(round(self.history_s / FRAME_DT))

    @property
    def horizon_frames(self) -> int:
        return int(round(self.horizon_s / FRAME_DT))


@dataclass(frozen=True)
class InteractionPair:
    """One mined scene: who, when, where. Distances and times are from the start frame."""

    file: int
    ego_id: int
    opponent_id: int
    frame: int
    interaction_point: tuple[float, float]
    leader: str
    ego_distance_m: float
    opponent_distance_m: float
    ego_time_s: float
    opponent_time_s: float
    kind: str
    rule: str
    case_id: int | None = None

    @property
    def recorded_first(self) -> str:
        """Who of the two reached the interaction point first in the recording (hindsight:
        a check of the rule, never an input)."""
        return "ego" if self.ego_time_s <= self.opponent_time_s else "opponent"

    def swapped(self) -> "InteractionPair":
        """The same scene with the roles swapped: the opponent is the ego (``scenes
        --ego-role`` picks one of the two; this gives the other)."""
        return replace(self, ego_id=self.opponent_id, opponent_id=self.ego_id,
                       leader="opponent" if self.leader == "ego" else "ego",
                       ego_distance_m=self.opponent_distance_m,
                       opponent_distance_m=self.ego_distance_m,
                       ego_time_s=self.opponent_time_s, opponent_time_s=self.ego_time_s)

    def to_json(self) -> dict:
        d = asdict(self)
        d["interaction_point"] = [round(v, 3) for v in self.interaction_point]
        for k in ("ego_distance_m", "opponent_distance_m", "ego_time_s", "opponent_time_s"):
            d[k] = round(d[k], 3)
        if self.case_id is None:
            del d["case_id"]
        return d


@dataclass(frozen=True)
class _Agent:
    track: Track
    path: ReferencePath
    s: np.ndarray  # arc length at each recorded frame [n]
    tree: cKDTree


def _prepare(track: Track, cfg: MiningConfig) -> _Agent | None:
    try:
        path = path_from_positions(track.xy)
    except DataError:
        return None
    if path.length < cfg.min_path_length_m:
        return None
    s, _ = longitudinal_states(path, track.xy, track.vxy)
    return _Agent(track, path, s, cKDTree(path.points))


def _first_close(a: _Agent, b: _Agent, cfg: MiningConfig) -> int | None:
    """Index on ``a``'s path of its interaction-point candidate against ``b``."""
    d, _ = b.tree.query(a.path.points)
    close = np.flatnonzero(d < cfg.conflict_distance_m)
    if len(close) == 0 or a.path.s[close[0]] < cfg.min_approach_m:
        return None
    i0 = close[0]
    stop = np.searchsorted(a.path.s, a.path.s[i0] + cfg.ip_search_m, side="right")
    run = np.arange(i0, min(stop, len(d)))
    run = run[d[run] < cfg.conflict_distance_m]
    return int(run[np.argmin(d[run])])


def _conflict(a: _Agent, b: _Agent, cfg: MiningConfig):
    """``(ip [2], s_a, s_b, kind)`` of the first conflict of two paths, or ``None``."""
    ia = _first_close(a, b, cfg)
    ib = _first_close(b, a, cfg) if ia is not None else None
    if ib is None:
        return None
    pa = a.path.points[ia]
    sb, _ = b.path.project(pa)
    if abs(float(sb) - b.path.s[ib]) > cfg.merge_length_m:
        return None  # the two paths' first conflicts are different places
    ip = 0.5 * (pa + b.path.xy(sb))
    s_a = float(a.path.project(ip, s_hint=a.path.s[ia], window_m=2.0)[0])
    s_b = float(b.path.project(ip, s_hint=float(sb), window_m=2.0)[0])
    ahead = (a.path.s > s_a) & (a.path.s <= s_a + cfg.merge_length_m)
    d_ahead, _ = b.tree.query(a.path.points[ahead]) if ahead.any() else (np.zeros(0), None)
    kind = "cross" if np.any(d_ahead > cfg.conflict_distance_m) else "merge"
    return ip, s_a, s_b, kind


ARRIVAL_TOL_M = 1e-6
"""How near the interaction point a recorded arc length counts as arrived there.

An interaction point that projects onto the very end of a path (the vehicle leaves the
recording at the conflict) equals that path's last recorded arc length up to rounding;
whether ``s >= s_ip`` held then turned on the last bit of the arc lengths, which numpy's
SIMD kernels (``hypot``, the smoothing's ``exp``) round differently with and without
AVX-512 (MA file 0, vehicles 120/122: mined on a baseline CPU, not on an AVX-512 one). A
micrometre is far above that rounding (about 1e-13 m) and far below any distance that
means something on a road."""


def _arrival(agent: _Agent, s_ip: float) -> int | None:
    """The first recorded frame at which ``agent`` is at ``s_ip`` or past it (within
    :data:`ARRIVAL_TOL_M`), or None."""
    reached = np.flatnonzero(agent.s >= s_ip - ARRIVAL_TOL_M)
    return int(agent.track.frames[reached[0]]) if len(reached) else None


def _start_frame(a: Track, b: Track, first_arrival: int, cfg: MiningConfig) -> int | None:
    start = first_arrival - cfg.horizon_frames
    earliest = max(a.first_frame, b.first_frame) + cfg.history_frames
    latest_end = min(a.last_frame, b.last_frame)
    if start < earliest or start + cfg.horizon_frames > latest_end:
        return None
    return start


def _leader_first(a: _Agent, b: _Agent, sa: float, sb: float, start: int,
                  road_map: RoadMap | None, cfg: MiningConfig,
                  kind: str = "cross") -> tuple[bool, str]:
    """Whether ``a`` leads, and by which rule of :mod:`data.rules` (what is known at
    the ``start`` frame only)."""
    if kind in SHARED_KINDS:
        return ((_to_go(a, sa, start), a.track.track_id)
                <= (_to_go(b, sb, start), b.track.track_id)), "lane"
    vmax = rules.speed_limit_mps(road_map)
    if road_map is not None and (road_map.yielding_ids or road_map.stops):
        lanes = [lanes_before(x.path, s, road_map, cfg.yield_lookback_m)
                 for x, s in ((a, sa), (b, sb))]
        ea, eb = (bool(set(ln.tolist()) & road_map.yielding_ids) for ln in lanes)
        if ea != eb:
            return eb, "map"
        stop = [rules.stop_line_s(x.path, s, ln, road_map, cfg.yield_lookback_m)
                for x, s, ln in ((a, sa, lanes[0]), (b, sb, lanes[1]))]
        if (stop[0] is None) != (stop[1] is None):
            return stop[0] is None, "map"  # the other one is past its line already
        if stop[0] is not None:
            ta, tb = (rules.stop_arrival_s(x.s, x.track.frames, st, start, x.track.length,
                                           _speed(x, start), vmax, FRAME_DT)
                      for x, st in ((a, stop[0]), (b, stop[1])))
            return (ta, _to_go(a, sa, start)) <= (tb, _to_go(b, sb, start)), "stop"
    ta, tb = (rules.free_drive_time_s(_to_go(x, s, start), _speed(x, start),
                                      rules.FREE_ACCEL_MPS2, vmax)
              for x, s in ((a, sa), (b, sb)))
    return (ta, a.track.track_id) <= (tb, b.track.track_id), "free"


def _speed(agent: _Agent, frame: int) -> float:
    return float(agent.track.speed[agent.track.index(frame)])


def _to_go(agent: _Agent, s_ip: float, frame: int) -> float:
    """Metres along the path from the vehicle at ``frame`` to ``s_ip``."""
    return s_ip - float(agent.s[agent.track.index(frame)])


def _overlap_ok(a: Track, b: Track, cfg: MiningConfig) -> bool:
    if a.case_id != b.case_id:
        return False
    common = min(a.last_frame, b.last_frame) - max(a.first_frame, b.first_frame)
    return common >= cfg.history_frames + cfg.horizon_frames


def _bbox_ok(a: _Agent, b: _Agent, margin: float) -> bool:
    lo_a, hi_a = a.path.points.min(0), a.path.points.max(0)
    lo_b, hi_b = b.path.points.min(0), b.path.points.max(0)
    return bool(np.all(lo_a - margin <= hi_b) and np.all(lo_b - margin <= hi_a))


def _any_conflict(a: _Agent, b: _Agent, cfg: MiningConfig):
    """:func:`_conflict`, else :func:`data.lanes.shared_lane`, if of ``cfg.kinds``."""
    hit = _conflict(a, b, cfg)
    if hit is None and set(SHARED_KINDS) & set(cfg.kinds):
        hit = shared_lane(a, b, cfg)
    return hit if hit is not None and hit[3] in cfg.kinds else None


def _pair(a: _Agent, b: _Agent, file: int, road_map: RoadMap | None,
          cfg: MiningConfig) -> InteractionPair | None:
    hit = _any_conflict(a, b, cfg)
    if hit is None:
        return None
    ip, sa, sb, kind = hit
    fa, fb = _arrival(a, sa), _arrival(b, sb)
    if fa is None or fb is None or abs(fa - fb) * FRAME_DT > cfg.max_arrival_gap_s + 1e-9:
        return None
    start = _start_frame(a.track, b.track, min(fa, fb), cfg)
    if start is None:
        return None
    a_leads, rule = _leader_first(a, b, sa, sb, start, road_map, cfg, kind)
    a_is_ego = a_leads == (cfg.ego == "leader")
    ego, opp = (a, b) if a_is_ego else (b, a)
    s_ego, s_opp, f_ego, f_opp = (sa, sb, fa, fb) if a_is_ego else (sb, sa, fb, fa)
    return _assemble(ego, opp, s_ego, s_opp, f_ego, f_opp, start=start, ip=ip,
                     ego_leads=a_leads == a_is_ego, kind=kind, rule=rule, file=file)


def _assemble(ego: _Agent, opp: _Agent, s_ego: float, s_opp: float, f_ego: int, f_opp: int,
              *, start: int, ip: np.ndarray, ego_leads: bool, kind: str, rule: str,
              file: int) -> InteractionPair:
    """The pair record: distances along each path and times from ``start`` to the
    interaction point at arc lengths ``s_*`` reached at frames ``f_*``."""
    return InteractionPair(
        file=file, ego_id=ego.track.track_id, opponent_id=opp.track.track_id, frame=start,
        interaction_point=(float(ip[0]), float(ip[1])),
        leader="ego" if ego_leads else "opponent",
        ego_distance_m=s_ego - float(ego.s[ego.track.index(start)]),
        opponent_distance_m=s_opp - float(opp.s[opp.track.index(start)]),
        ego_time_s=round((f_ego - start) * FRAME_DT, 6),
        opponent_time_s=round((f_opp - start) * FRAME_DT, 6), kind=kind, rule=rule,
        case_id=ego.track.case_id)


def prepare_agents(table: TrackTable, config: MiningConfig | None = None) -> dict:
    """``{(case_id, track_id): agent}`` for every track of ``table`` with a reference
    path: the path and the arc length at each recorded frame, the expensive part of
    mining. Hand it to :func:`mine_pairs` and :func:`data.contest.contested_start` to
    compute it once per file."""
    cfg = config or MiningConfig()
    agents = {}
    for track in table.tracks():
        agent = _prepare(track, cfg)
        if agent is not None:
            agents[(track.case_id, track.track_id)] = agent
    return agents


def mine_pairs(table: TrackTable, file: int = 0, road_map: RoadMap | None = None,
               config: MiningConfig | None = None,
               agents: dict | None = None) -> list[InteractionPair]:
    """All interaction pairs of one track file, in deterministic order (``agents``:
    :func:`prepare_agents` of ``table`` with the same ``config``, if already made)."""
    cfg = config or MiningConfig()
    agents = list((prepare_agents(table, cfg) if agents is None else agents).values())
    pairs = []
    for i, a in enumerate(agents):
        for b in agents[i + 1:]:
            if not _overlap_ok(a.track, b.track, cfg):
                continue
            if not _bbox_ok(a, b, cfg.conflict_distance_m):
                continue
            p = _pair(a, b, file, road_map, cfg)
            if p is not None:
                pairs.append(p)
    pairs.sort(key=lambda p: (p.file, p.case_id or 0, p.frame, p.ego_id, p.opponent_id))
    return pairs


def pair_for(table: TrackTable, ego_id: int, opponent_id: int, frame: int, file: int = 0,
             road_map: RoadMap | None = None, config: MiningConfig | None = None,
             case_id: int | None = None) -> InteractionPair:
    """The pair of two named vehicles at a chosen start frame (ego as named).

    Raises :class:`DataError` when a vehicle is unknown or not observed with its history
    at ``frame``, or their paths do not conflict ahead of both.
    """
    cfg = config or MiningConfig()
    agents = []
    for tid in (ego_id, opponent_id):
        try:
            track = table.by_id(tid, case_id)
        except KeyError:
            raise DataError(f"no vehicle {tid} in {table.source}") from None
        if not track.observed(frame - cfg.history_frames, frame):
            raise DataError(f"vehicle {tid} is not observed at frames "
                            f"{frame - cfg.history_frames}..{frame}")
        agent = _prepare(track, cfg)
        if agent is None:
            raise DataError(f"vehicle {tid} barely moves: no reference path")
        agents.append(agent)
    ego, opp = agents
    hit = _any_conflict(ego, opp, cfg)
    if hit is None:
        raise DataError(f"the paths of vehicles {ego_id} and {opponent_id} do not conflict")
    ip, se, so, kind = hit
    fe, fo = _arrival(ego, se), _arrival(opp, so)
    if fe is None or fo is None or min(fe, fo) <= frame:
        raise DataError(f"at frame {frame} a vehicle has already passed the interaction point")
    ego_leads, rule = _leader_first(ego, opp, se, so, frame, road_map, cfg, kind)
    return _assemble(ego, opp, se, so, fe, fo, start=frame, ip=ip, ego_leads=ego_leads,
                     kind=kind, rule=rule, file=file)


def constant_velocity_gap_s(pair: InteractionPair, table: TrackTable,
                            min_speed_mps: float = 0.5) -> float:
    """How much later the opponent than the ego would reach the interaction point if both
    kept their start-frame speeds (``< 0``: the opponent first). Speeds below
    ``min_speed_mps`` count as that speed. A pair with a small gap is *contested*: at
    constant speed they would meet, so someone has to give way and the drivers' styles,
    not the arrival order, can decide who does."""
    def time_to_go(track_id: int, distance: float) -> float:
        track = table.by_id(track_id, pair.case_id)
        v = float(track.speed[track.index(pair.frame)])
        return distance / max(v, min_speed_mps)
    return (time_to_go(pair.opponent_id, pair.opponent_distance_m)
            - time_to_go(pair.ego_id, pair.ego_distance_m))
