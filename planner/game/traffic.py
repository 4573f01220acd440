"""Non-reactive traffic in the game: obstacles compiled onto the tree's sub-step grid.

The planned agents' safety check (:func:`planner.game.safety.agent_clear`) includes every
obstacle (:class:`data.traffic.Obstacle`: a recorded future or a predicted mode) at the
same sub-steps as the pair's own check: sub-step ``u`` of the tree is the time
``t_root + u dt / substeps``, ``u = 0 .. N substeps``. An overlap of an agent's grown
box with an obstacle's box grown by the same margin is unsafe, **except from behind**:
when the obstacle's centre lies behind the agent's rear (its offset along the agent's
heading is below minus the agent's grown half length). A replayed or predicted vehicle
cannot brake for the planned one, so a follower in its lane would otherwise make every
slower plan unsafe; being run into from behind is the follower's fault (nuPlan counts
such collisions as not at fault, too).

**Culling** (what keeps ten obstacles cheap): for each agent, step ``t`` and obstacle,
the interval of the agent's arc length in which its centre can come within the sum of
the two bounding-circle radii (plus one path sample) of the obstacle's centre at any
sub-step of step ``t``; computed once per game on the path samples the agent can reach
by then. The kernel tests boxes only for the obstacles whose interval meets the arc
the agent covers in the step, and lists per (agent, step) only the obstacles that have
an interval at all.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .config import PlannerConfig

FAR = 1e9  # where an absent obstacle is put: no circle test passes


class TrafficArrays(NamedTuple):
    """``pose [V, U, 4]`` (x, y, cos, sin of each obstacle at each sub-step; absent:
    :data:`FAR`), ``half [V, 2]`` (grown half length and width), ``radius [V]``
    (bounding-circle radii), ``near [M, N, V]`` (per planned agent and step, the obstacles
    that can come near, the first ``count`` valid), ``count [M, N]``, ``lo``/``hi [M, N, V]``
    (their arc-length intervals, aligned with ``near``)."""

    pose: np.ndarray
    half: np.ndarray
    radius: np.ndarray
    near: np.ndarray
    count: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def _poses(obstacles, cfg: PlannerConfig, t_root: float, margin: float):
    u = cfg.horizon * cfg.substeps + 1
    times = t_root + np.arange(u) * (cfg.dt / cfg.substeps)
    pose = np.zeros((len(obstacles), u, 4))
    pose[:, :, :2] = FAR
    pose[:, :, 2] = 1.0
    half = np.zeros((len(obstacles), 2))
    for i, ob in enumerate(obstacles):
        xy, h, ok = ob.at(times)
        pose[i, ok, :2] = xy[ok]
        pose[i, ok, 2], pose[i, ok, 3] = np.cos(h[ok]), np.sin(h[ok])
        half[i] = ob.length / 2 + margin, ob.width / 2 + margin
    return pose, half, np.hypot(half[:, 0], half[:, 1])


def _intervals(path: np.ndarray, ds: float, s0: float, vmax: float, r_agent: float,
               pose, radius, cfg: PlannerConfig):
    """Per step: ``(obstacle indices, lo, hi)`` of the obstacles the agent can meet."""
    sub, n = cfg.substeps, path.shape[1]
    out = []
    for t in range(cfg.horizon):
        i0 = max(0, int(s0 / ds) - 1)
        i1 = min(n - 1, int((s0 + vmax * (t + 1) * cfg.dt) / ds) + 2)
        pts = path[:2, i0:i1 + 1].T  # [P, 2]
        q = pose[:, t * sub:(t + 1) * sub + 1, :2]  # [V, sub + 1, 2]
        d2 = ((pts[None, :, None] - q[:, None]) ** 2).sum(-1).min(-1)  # [V, P]
        hit = d2 <= ((r_agent + radius + ds) ** 2)[:, None]
        idx = np.flatnonzero(hit.any(1))
        first = np.argmax(hit[idx], axis=1)
        last = hit.shape[1] - 1 - np.argmax(hit[idx, ::-1], axis=1)
        out.append((idx, (i0 + first) * ds - ds, (i0 + last) * ds + ds))
    return out


def traffic_arrays(obstacles, paths, starts, vmax, radii, cfg: PlannerConfig,
                   t_root: float = 0.0) -> TrafficArrays:
    """The compiled traffic of a game: ``paths`` ``[(path [5, n], ds)] x M`` (the agents'
    uniform paths), ``starts [M]`` their arc lengths, ``vmax [M]``, ``radii [M]`` their
    grown bounding-circle radii; ``t_root``: the time (s, the obstacles' clock) of the
    tree's root."""
    obstacles = list(obstacles or ())
    v, n, m = len(obstacles), cfg.horizon, len(paths) if paths is not None else 2
    pose, half, radius = _poses(obstacles, cfg, t_root, cfg.collision_margin_m)
    near = np.zeros((m, n, v), np.int32)
    count = np.zeros((m, n), np.int32)
    lo, hi = np.full((m, n, v), np.inf), np.full((m, n, v), -np.inf)
    if v:
        for a in range(m):
            path, ds = paths[a]
            steps = _intervals(path, ds, starts[a], vmax[a], radii[a], pose, radius, cfg)
            for t, (idx, l, h) in enumerate(steps):
                k = len(idx)
                near[a, t, :k], count[a, t] = idx, k
                lo[a, t, :k], hi[a, t, :k] = l, h
    return TrafficArrays(np.ascontiguousarray(pose), half, radius, near, count, lo, hi)


def no_traffic(cfg: PlannerConfig) -> TrafficArrays:
    return traffic_arrays((), None, None, None, None, cfg)


def near_vehicles(tr: TrafficArrays, obstacles) -> tuple[int, ...]:
    """The ids of the vehicles some agent can meet in some step (sorted)."""
    ids = {obstacles[i].vehicle_id for a in range(tr.count.shape[0])
           for t in range(tr.count.shape[1])
           for i in tr.near[a, t, :tr.count[a, t]]}
    return tuple(sorted(int(i) for i in ids))
