"""Contested start states: where the drivers' styles, not the start state, decide.

A mined pair starts ``horizon_s`` before the first human reaches the interaction point
(:mod:`data.mining`). In a roundabout that is often too late to be an open question:
the entering driver has crept up to the yield line slowly (it was yielding) and is a
few metres from the conflict, the circulating one is 20-30 m away, and whoever
accelerates first simply clears the point before the other arrives. Nobody then has to
give way, and no courtesy can change the order.

**Free-drive arrival.** Each vehicle accelerates at ``accel_mps2`` (default 1 m/s^2, a
comfortable speed-up, capped at the speed limit) from its recorded speed, as it would
with the road to itself; its free-drive arrival is when it reaches the interaction
point so. A vehicle that owes an all-way stop at that frame (:func:`data.rules.owed_stop_s`,
from that frame and its past) first comes to rest at its stop point, changing speed at
most ``accel_mps2`` either way, then drives off from rest
(:func:`data.rules.stop_and_go_time_s`): a driver who must stop arrives that much later,
and a pair that looks contested only while the stop is forgotten is not. The
*free-drive gap* is the opponent's arrival minus the ego's (``< 0``: the opponent
first). When it is small, both would reach the conflict together, so one of
them has to yield. Unlike the constant-velocity gap
(:func:`data.mining.constant_velocity_gap_s`), it does not count a driver who is
creeping at 1 m/s as one who will still need 10 s.

**Contested start** (:func:`contested_start`): the latest frame, from the mined start
frame back to ``max_back_s`` earlier, at which

* the free-drive gap is at most ``max_gap_s``,
* both vehicles move at ``min_speed_mps`` or more (a queue standing still is not a
  two-car interaction: whoever stands waits for somebody else), and
* both free-drive arrivals are ``min_time_s`` or more away (time to show a style),

with the full history recorded before it. The rule reads the start state only, never
what the humans then did.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from .errors import DataError, require_positive
from .mining import InteractionPair, MiningConfig, _prepare
from .rules import free_drive_time_s, owed_stop_s, stop_and_go_time_s, stop_line_before
from .tracks import FRAME_DT, TrackTable


@dataclass(frozen=True)
class ContestConfig:
    """Thresholds of :func:`contested_start` (see the module docstring)."""

    max_gap_s: float = 0.3
    accel_mps2: float = 1.0
    max_back_s: float = 3.0
    min_speed_mps: float = 1.0
    min_time_s: float = 2.0

    def __post_init__(self) -> None:
        require_positive(self, ("max_gap_s", "accel_mps2", "min_time_s"))
        if not (self.max_back_s >= 0 and self.min_speed_mps >= 0):
            raise DataError("ContestConfig.max_back_s and min_speed_mps must be >= 0")


def _free_drive(pair: InteractionPair, table: TrackTable, vmax_mps: float,
                accel_mps2: float, stops=(None, None)) -> tuple[list[float], list[float]]:
    """``([ego, opponent] free-drive arrival times, [ego, opponent] speeds)`` at the
    pair's start frame; ``stops``: each one's owed stop, metres ahead (None: none)."""
    times, speeds = [], []
    for track_id, distance, stop in ((pair.ego_id, pair.ego_distance_m, stops[0]),
                                     (pair.opponent_id, pair.opponent_distance_m, stops[1])):
        track = table.by_id(track_id, pair.case_id)
        speeds.append(float(track.speed[track.index(pair.frame)]))
        times.append(free_drive_time_s(distance, speeds[-1], accel_mps2, vmax_mps)
                     if stop is None else
                     stop_and_go_time_s(stop, distance, speeds[-1], accel_mps2, vmax_mps))
    return times, speeds


def _lines(agents, s_ip, road_map, mcfg: MiningConfig) -> list:
    """Each agent's all-way-stop line before its interaction point (arc length on its
    mining path; None: none, or no map)."""
    return [stop_line_before(a.path, s, road_map, mcfg.yield_lookback_m)
            for a, s in zip(agents, s_ip)]


def _owed_ahead(agents, lines, frame: int) -> tuple:
    """Each agent's owed stop at ``frame``, metres ahead of it (None: none)."""
    out = []
    for a, line in zip(agents, lines):
        i = a.track.index(frame)
        stop = None if line is None else owed_stop_s(line, a.s, a.track.speed, i,
                                                     a.track.length)
        out.append(None if stop is None else stop - float(a.s[i]))
    return tuple(out)


def _pair_agents(pair: InteractionPair, table: TrackTable, mcfg: MiningConfig,
                 prepared: dict | None):
    """The pair's two prepared agents (None if either has no path) and their
    interaction points' arc lengths."""
    keys = [(pair.case_id, t) for t in (pair.ego_id, pair.opponent_id)]
    agents = ([prepared.get(k) for k in keys] if prepared is not None else
              [_prepare(table.by_id(t, c), mcfg) for c, t in keys])
    if any(a is None for a in agents):
        return None, None
    return agents, [float(a.s[a.track.index(pair.frame)]) + d
                    for a, d in zip(agents, (pair.ego_distance_m, pair.opponent_distance_m))]


def contested_start(pair: InteractionPair, table: TrackTable, vmax_mps: float,
                    config: ContestConfig | None = None,
                    mining: MiningConfig | None = None,
                    prepared: dict | None = None, *,
                    road_map=None) -> InteractionPair | None:
    """``pair`` re-timed to its contested start frame (distances and times to the
    interaction point from there), or ``None`` if no frame qualifies. ``prepared``:
    :func:`data.mining.prepare_agents` of ``table`` with ``mining``, if already made
    (otherwise the pair's two paths are prepared here); ``road_map``: the map whose
    all-way stops the free drive heeds (None: none)."""
    cfg, mcfg = config or ContestConfig(), mining or MiningConfig()
    agents, s_ip = _pair_agents(pair, table, mcfg, prepared)
    if agents is None:
        return None
    lines = _lines(agents, s_ip, road_map, mcfg)
    for back in range(int(round(cfg.max_back_s / FRAME_DT)) + 1):
        frame = pair.frame - back
        if not all(a.track.observed(frame - mcfg.history_frames, frame) for a in agents):
            return None
        d = [s - float(a.s[a.track.index(frame)]) for a, s in zip(agents, s_ip)]
        q = replace(pair, frame=frame, ego_distance_m=d[0], opponent_distance_m=d[1],
                    ego_time_s=round(pair.ego_time_s + back * FRAME_DT, 6),
                    opponent_time_s=round(pair.opponent_time_s + back * FRAME_DT, 6))
        t, v = _free_drive(q, table, vmax_mps, cfg.accel_mps2, _owed_ahead(agents, lines, frame))
        if (abs(t[1] - t[0]) <= cfg.max_gap_s + 1e-9 and min(v) >= cfg.min_speed_mps
                and min(t) >= cfg.min_time_s):
            return q
    return None


def free_drive_gap_s(pair: InteractionPair, table: TrackTable, vmax_mps: float,
                     accel_mps2: float = ContestConfig.accel_mps2, *, road_map=None,
                     mining: MiningConfig | None = None) -> float:
    """The opponent's free-drive arrival minus the ego's at the pair's start frame (the
    owed stops of ``road_map``'s all-way stops heeded, as :func:`contested_start`)."""
    stops = (None, None)
    if road_map is not None and road_map.stops:
        mcfg = mining or MiningConfig()
        agents, s_ip = _pair_agents(pair, table, mcfg, None)
        if agents is not None:
            stops = _owed_ahead(agents, _lines(agents, s_ip, road_map, mcfg), pair.frame)
    (t_ego, t_opp), _ = _free_drive(pair, table, vmax_mps, accel_mps2, stops)
    return t_opp - t_ego
