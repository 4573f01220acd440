"""The recorded traffic in a closed loop: what the world replays, what the planners see,
and the collisions with it.

* **The world** replays every other recorded vehicle from the log, non-reactively
  (nuPlan's and Waymax's log-replay agents): ``world`` holds their recorded futures as
  :class:`data.traffic.Obstacle` s on the loop's clock (t = 0 at the start frame).
* **The planners** (the ego's and the opponent's, and the ego's inference searches) see
  the traffic through ``kind`` (the ``--traffic`` vocabulary): ``log`` — the world's
  recorded futures; ``predicted`` — ``view(k)``, the composition root's predictions at
  step ``k``, refreshed every ``every`` steps (the planner places a view made ``j``
  steps ago on its clock, so it ages correctly); ``none`` — nothing.
* **Collisions** with traffic are counted apart from the pair's: a (planned agent,
  traffic vehicle) pair counts once, at the first step their true boxes overlap; it is
  *at fault* unless the traffic vehicle ran into the planned one from behind (its centre
  behind the planned vehicle's rear, the rule of :mod:`planner.game.traffic`) or the planned
  one was standing (speed below :data:`STOPPED_MPS`): a replayed vehicle cannot brake
  for a planned one that drives slower than the recorded car did (nuPlan's at-fault
  rule leaves out the same two cases).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from data.traffic import TRAFFIC_SOURCES

from ..game.safety import boxes_overlap

STOPPED_MPS = 0.1


@dataclass(frozen=True)
class LoopTraffic:
    kind: str = "none"
    world: tuple = ()
    view: Callable | None = None
    every: int = 5

    def __post_init__(self) -> None:
        if self.kind not in TRAFFIC_SOURCES:
            raise ValueError(f"unknown traffic source {self.kind!r} (choose from "
                            f"{', '.join(TRAFFIC_SOURCES)})")
        if (self.kind == "predicted") != (self.view is not None):
            raise ValueError("a traffic view is needed for predicted traffic, and only there")
        if self.every < 1:
            raise ValueError("the traffic view's refresh period must be >= 1 step")
        object.__setattr__(self, "world", tuple(self.world))

    @property
    def vehicles(self) -> int:
        return len({o.vehicle_id for o in self.world})


class TrafficSeen:
    """The planners' view of the traffic, step by step (refreshed as ``traffic`` says)."""

    def __init__(self, traffic: LoopTraffic) -> None:
        self.traffic, self.cached = traffic, []

    def at(self, k: int) -> list:
        t = self.traffic
        if t.kind == "log":
            return list(t.world)
        if t.kind == "predicted":
            if k % t.every == 0:
                self.cached = list(t.view(k))
            return self.cached
        return []


def contact_kind(pose, half_length: float, speed: float, other_xy) -> str:
    """Whose fault a contact of a car at ``pose`` ``(x, y, heading)`` with a vehicle
    centred at ``other_xy`` is (the rule of the module docstring): ``behind`` (the other's
    centre behind this car's rear: it ran into this one), ``stopped`` (this car stood,
    below :data:`STOPPED_MPS`), else ``at_fault``."""
    x, y, h = pose
    ahead = (other_xy[0] - x) * np.cos(h) + (other_xy[1] - y) * np.sin(h)
    return "behind" if ahead < -half_length else \
        "stopped" if speed < STOPPED_MPS else "at_fault"


class TrafficWorld:
    """The replayed vehicles' true poses and the collisions with them."""

    def __init__(self, traffic: LoopTraffic, sizes, sim_dt: float) -> None:
        self.obstacles = list(traffic.world)
        self.half = [(length / 2, width / 2) for length, width in sizes]
        self.sim_dt = sim_dt
        self.hits: dict = {}  # (agent, vehicle id) -> (step, "at_fault" | "behind" | "stopped")
        self.xy, self.heading = [], []
        self._table = None  # every step's poses, tabulated at the first call of poses

    def poses(self, k: int):
        """``(xy [V, 2], heading [V], valid [V])`` of the world's vehicles at step ``k``
        (every step's computed once, at the first call: one interpolation a vehicle)."""
        if self._table is None:
            self._table = self._tabulate()
        xy, h, ok = self._table
        if k >= len(ok):  # past every recording: nobody there
            v = len(self.obstacles)
            return np.full((v, 2), np.nan), np.full(v, np.nan), np.zeros(v, bool)
        return xy[k].copy(), h[k].copy(), ok[k].copy()

    def _tabulate(self):
        """``(xy [K, V, 2], heading [K, V], valid [K, V])`` at steps ``0 .. K - 1``, K
        covering the longest recording."""
        v = len(self.obstacles)
        end = max((ob.t0 + ob.dt * (len(ob.xy) - 1) for ob in self.obstacles), default=0.0)
        n = max(1, int(np.ceil(end / self.sim_dt)) + 2)
        t = np.arange(n) * self.sim_dt
        xy, h, ok = np.full((n, v, 2), np.nan), np.full((n, v), np.nan), np.zeros((n, v), bool)
        for i, ob in enumerate(self.obstacles):
            xy[:, i], h[:, i], ok[:, i] = ob.at(t)
        return xy, h, ok

    def observe(self, k: int, poses, speeds) -> None:
        """Records step ``k``'s traffic poses and any new contact with the planned
        vehicles at ``poses [(x, y, heading)] x M`` moving at ``speeds [M]``."""
        xy, heading, ok = self.poses(k)
        self.xy.append(xy)
        self.heading.append(heading)
        for i in np.flatnonzero(ok):
            ob = self.obstacles[i]
            for a, (x, y, h) in enumerate(poses):
                key = (a, ob.vehicle_id)
                if key in self.hits:
                    continue
                hl, hw = self.half[a]
                if boxes_overlap((x, y, h, hl, hw), (xy[i, 0], xy[i, 1], heading[i],
                                                     ob.length / 2, ob.width / 2)):
                    self.hits[key] = (k, contact_kind((x, y, h), hl, speeds[a], xy[i]))

    def summary(self) -> dict:
        """Counts, the vehicles hit and every contact as ``[agent, vehicle id, step,
        kind]`` (kind: ``at_fault``, ``behind`` or ``stopped``)."""
        return {"traffic_collisions": len(self.hits),
                "traffic_collisions_at_fault": sum(k == "at_fault" for _, k in
                                                   self.hits.values()),
                "traffic_hit": sorted({vid for (_, vid) in self.hits}),
                "traffic_contacts": sorted([a, vid, k, kind] for (a, vid), (k, kind)
                                           in self.hits.items())}
