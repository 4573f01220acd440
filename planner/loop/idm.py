"""The Intelligent Driver Model along a path: a reactive driver with no style (issue 46).

The field's reactive agents on logged data (nuPlan's "smart agents", Waymax's, highway-env's,
MetaDrive's) follow their lane with the **IDM** of Treiber, Hennecke & Helbing (2000):

    a = a_max [1 - (v / v_des)^delta - (s* / gap)^2],
    s* = s_0 + max(0, v T + v (v - v_lead) / (2 sqrt(a_max b))),

with nuPlan's defaults (:class:`IdmConfig`): minimum gap ``s_0`` 1.0 m, headway ``T``
1.5 s, acceleration ``a_max`` 1.0 m/s^2, comfortable braking ``b`` 2.0 m/s^2, ``delta``
4; the result held to the game's braking ``[-max_decel, a_max]``. The desired speed is the
path's speed envelope (the limit, and the turns' lateral-acceleration bound of
:mod:`planner.game.curves`) at the driver and over the next ``lookahead_s`` at its
speed, so that it slows into a turn before it is in it.

**Leaders** on its path: the nearest recorded vehicle ahead within :data:`LANE_M` of the
path (``gap`` bumper to bumper, its speed), the other driver of the pair once both are
past a merge (the one whose conflict point is nearer behind), and, where it must yield, a
**virtual stopped vehicle** at the conflict point:

* it must yield when the start frame's rules (:mod:`data.rules`, the pair's ``leader``)
  give the other the right of way, and only while the other has not passed the point
  (its rear beyond it) and would reach it, at its speed, less than ``critical_gap_s``
  after the driver itself would have cleared it (at its speed, at least 1 m/s): gap
  acceptance, with the 3-4 s critical gaps measured at roundabout entries, so that a
  driver who is stopped or far away is not waited for;
* once its own front is past the stop point (it committed), it no longer yields;
* an owed stop (an all-way stop line, :func:`data.rules.owed_stop_s`) is a stopped
  vehicle at the line until it has stopped there.

Units: metres, seconds; ``s`` arc length along the driver's own path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from data.errors import require_positive

LANE_M = 2.0  # a vehicle within this of the path's centreline is on it


@dataclass(frozen=True)
class IdmConfig:
    """IDM's parameters (nuPlan's defaults) and the yielding rule's."""

    min_gap_m: float = 1.0
    headway_s: float = 1.5
    accel_mps2: float = 1.0
    decel_mps2: float = 2.0
    exponent: float = 4.0
    max_decel_mps2: float = 3.0  # the game's strongest braking
    critical_gap_s: float = 3.5
    clearance_m: float = 2.0  # the stop point: its front this far before the conflict point
    lookahead_s: float = 2.0

    def __post_init__(self) -> None:
        require_positive(self, ("min_gap_m", "headway_s", "accel_mps2", "decel_mps2",
                                "exponent", "max_decel_mps2", "critical_gap_s",
                                "clearance_m", "lookahead_s"), ValueError)


def idm_acceleration(v: float, v_desired: float, gap: float | None, v_lead: float,
                     cfg: IdmConfig) -> float:
    """IDM's acceleration (m/s^2) at speed ``v`` toward ``v_desired`` behind a leader
    ``gap`` m ahead (bumper to bumper; None: a free road) driving at ``v_lead``."""
    free = 1.0 - (v / max(v_desired, 0.1)) ** cfg.exponent
    interaction = 0.0
    if gap is not None:
        s_star = cfg.min_gap_m + max(0.0, v * cfg.headway_s + v * (v - v_lead) / (
            2.0 * math.sqrt(cfg.accel_mps2 * cfg.decel_mps2)))
        interaction = (s_star / max(gap, 0.01)) ** 2
    a = cfg.accel_mps2 * (free - interaction)
    return float(min(max(a, -cfg.max_decel_mps2), cfg.accel_mps2))


@dataclass(frozen=True)
class PairView:
    """What an IDM driver of a pair knows at a step (all along its own path unless
    said): its state ``s``, ``v``, length, owed stop ``stop_s`` (inf: none), its
    conflict point ``s_ip`` and whether it ``leads`` there by the rules; the other
    driver's distance past *its* conflict point ``other_past`` (m, negative before it),
    speed and length; the leader nearest ahead among the recorded vehicles
    ``(gap, speed)`` or None; the speed envelope ``envelope(s0, s1) -> float``, the least
    desired speed over ``[s0, s1]``; whether the paths run on together after the point
    (``merge``; a crossing's do not)."""

    s: float
    v: float
    length: float
    stop_s: float
    s_ip: float
    leads: bool
    other_past: float
    other_v: float
    other_length: float
    traffic_leader: tuple[float, float] | None
    envelope: object
    merge: bool = False  # the paths run on together after the point (a merge)


def _yield_gap(p: PairView, cfg: IdmConfig) -> float | None:
    """The gap to the virtual stopped vehicle at the conflict point, or None."""
    stop_front = p.s_ip - cfg.clearance_m
    front = p.s + 0.5 * p.length
    if p.leads or front > stop_front or p.other_past > 0.5 * p.other_length:
        return None
    other_arrives = -p.other_past / max(p.other_v, 0.1)
    clears = (p.s_ip + 0.5 * p.length + cfg.clearance_m - p.s) / max(p.v, 1.0)
    if other_arrives > clears + cfg.critical_gap_s:
        return None  # the gap is accepted
    return stop_front - front


def _merge_gap(p: PairView) -> tuple[float, float] | None:
    """The other driver as a leader on a shared path after a merge: both past the point,
    it further along (``(gap, speed)``), else None."""
    mine = p.s - p.s_ip
    if not p.merge or p.other_past <= 0 or mine > p.other_past or mine < -30.0:
        return None
    gap = p.other_past - mine - 0.5 * (p.length + p.other_length)
    return gap, p.other_v


def idm_action(p: PairView, cfg: IdmConfig = IdmConfig()) -> float:
    """The IDM driver's acceleration (m/s^2) at the step (module docstring): the least
    of IDM's against each leader it has (a free road if none)."""
    v_des = p.envelope(p.s, p.s + max(p.v, 1.0) * cfg.lookahead_s)
    leaders = [lead for lead in (p.traffic_leader, _merge_gap(p)) if lead is not None]
    gap = _yield_gap(p, cfg)
    if gap is not None:
        leaders.append((gap, 0.0))
    if math.isfinite(p.stop_s) and p.s + 0.5 * p.length <= p.stop_s + 1e-6:
        leaders.append((p.stop_s - p.s - 0.5 * p.length + cfg.min_gap_m, 0.0))
    if not leaders:
        return idm_acceleration(p.v, v_des, None, 0.0, cfg)
    return min(idm_acceleration(p.v, v_des, g, vl, cfg) for g, vl in leaders)


def envelope_of(g, who: int):
    """``envelope(s0, s1)``: the least of agent ``who``'s speed envelope in the compiled
    game ``g`` (:class:`planner.game.game.GameArrays`) over ``[s0, s1]`` m."""
    env, ds = g.envelope[who], float(g.ds[who])
    n = len(env)

    def least(s0: float, s1: float) -> float:
        i0 = min(max(int(s0 / ds), 0), n - 1)
        i1 = min(max(int(math.ceil(s1 / ds)), i0), n - 1)
        return float(np.min(env[i0:i1 + 1]))
    return least


def traffic_leader(path, s: float, length: float, world, k: int
                   ) -> tuple[float, float] | None:
    """``(gap bumper to bumper, speed)`` of the nearest recorded vehicle ahead on
    ``path`` (a :class:`data.refpath.ReferencePath`) at step ``k`` of ``world`` (a
    :class:`planner.loop.loop_traffic.TrafficWorld`), within 60 m of the driver; None
    if there is none. Speeds by the step's forward difference."""
    if not world.obstacles:
        return None
    xy, _, ok = world.poses(k)
    nxt, _, ok1 = world.poses(k + 1)
    here = path.xy(np.array([s]))[0]
    near = np.flatnonzero(ok & (np.hypot(*(xy - here).T) <= 60.0))
    if len(near) == 0:
        return None
    s_ob, d = path.project(xy[near], s_hint=np.full(len(near), s + 30.0), window_m=60.0)
    lengths = np.array([world.obstacles[i].length for i in near])
    gap = s_ob - s - 0.5 * (length + lengths)
    on = (np.abs(d) <= LANE_M) & (s_ob > s)
    if not on.any():
        return None
    j = int(np.flatnonzero(on)[np.argmin(gap[on])])
    i = near[j]
    speed = float(np.hypot(*(nxt[i] - xy[i]))) / world.sim_dt if ok1[i] else 0.0
    return float(gap[j]), speed


@dataclass(frozen=True)
class IdmOpponent:
    """The IDM driver as the opponent (``opponent_driver="idm"``,
    :mod:`planner.loop.idm`): whether it has the right of way at the conflict by the
    start frame's rules (``leads``), whether the two paths run on together after it
    (``merge``) and IDM's parameters. It sees the recorded traffic as it is (the
    world's vehicles), as nuPlan's IDM agents do."""

    leads: bool
    merge: bool
    config: IdmConfig = field(default_factory=IdmConfig)


def pair_view(loop, who: int, k: int, st: np.ndarray, leads: bool, merge: bool) -> PairView:
    """What car ``who`` (0 the ego, 1 the opponent) of the pair's loop ``loop`` knows at
    step ``k`` from the state ``st [2, 2]``, as an IDM driver reads it."""
    me, other = ((loop.ego, loop.opponent), (loop.opponent, loop.ego))[who]
    s, v = float(st[who, 0]), float(st[who, 1])
    return PairView(s=s, v=v, length=me.length, stop_s=loop.outcome.owed[who],
                    s_ip=loop.s_ip[who], leads=leads,
                    other_past=float(st[1 - who, 0]) - loop.s_ip[1 - who],
                    other_v=float(st[1 - who, 1]), other_length=other.length,
                    traffic_leader=traffic_leader(me.path, s, me.length, loop.world, k),
                    envelope=envelope_of(loop.g0, who), merge=merge)


def opponent_action(loop, k: int, st: np.ndarray) -> float:
    """The IDM opponent's acceleration at step ``k`` of the pair's loop ``loop`` (its
    ``idm``, an :class:`IdmOpponent`; agent 1 the opponent) from the state ``st [2, 2]``."""
    idm = loop.idm
    return idm_action(pair_view(loop, 1, k, st, idm.leads, idm.merge), idm.config)
