"""Compiled safety constraints (paper Sec. III-C): box collision at sub-steps and both
vehicles staying on their paths.

* Collision: separating-axis test of two oriented boxes grown by a margin, after a cheap
  bounding-circle rejection (two boxes can only overlap when their centres are at most
  ``r_sum``, the sum of their bounding-circle radii, apart).
* :func:`pair_clear` checks two agents over one step of ``dt`` at ``substeps``
  sub-steps. It first rules out collisions it can prove impossible, cheapest first, and
  only then runs the sub-step tests, so the answer is exactly that of the sub-step tests:

  1. *Clearance* (:func:`clearance`): for every sample of each path inside the game's
     reachable window, a lower bound on its distance to the other path's reachable
     window. A path point is at most the arc length travelled from a sample away from
     it, so when ``clear[i0] - (s1 - i0 ds) > r_sum`` for either vehicle (``i0`` the
     sample at the step's start, ``s1`` its arc length at the end), no sub-step can
     bring the boxes together.
  2. *Reach*: the vehicles start the step further apart than ``r_sum`` plus the arc
     lengths both cover in it.
  3. Sub-steps, stopping early once the distance left exceeds ``r_sum`` plus what both
     still cover in the step.
* :func:`agent_clear` checks one agent's own constraints: its path end, and the game's
  non-reactive traffic at the same sub-steps (:func:`traffic_clear`,
  :mod:`planner.game.traffic`).
* :func:`step_clear` is what one agent's action decides once the agents before it in
  the step have chosen theirs: its own constraints and its pairs with each of them.
* :func:`move_clear` is :func:`step_clear` as the kernels call it, with the agent's
  *limit* (its path end, or the point of a stop line it has not stopped at yet,
  :func:`limit_after`) and its speed envelope (the turns' speed limit,
  :mod:`planner.game.curves`) tested first, in line; agent 0 with no traffic in reach of
  the step has nothing else to test.

**Stop lines** (an all-way stop's; the rule is :func:`data.rules.owed_stop_s`'s): an
agent that owes a stop may not move its centre past ``g.stop[i]`` (where its front
reaches the line) until it has stopped: a step that ends at a speed of at most
``STOP_SPEED_MPS`` with the centre at or past ``g.stop[i] - STOP_ZONE_M``
(:func:`data.rules.stopped_at`'s constants, compiled in). Before that
its limit is the stop point (:func:`start_limit`), after it the path end; while the
limit is a stop point, every step must also end where the agent can still stop before
it at ``STOP_DECEL_MPS2`` (:func:`within_limit`; the owed stop's own test at the start
frame), so that no plan ends the horizon too fast for its line.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from data.rules import STOP_DECEL_MPS2, STOP_SPEED_MPS, STOP_ZONE_M

HALF_INV_DECEL = 0.5 / STOP_DECEL_MPS2

from .dynamics import advance, pose_cs


@njit(cache=True, _nrt=False)
def boxes_overlap(b1, b2):
    """Whether two oriented boxes ``(x, y, heading, half length, half width)`` overlap."""
    x1, y1, h1, hl1, hw1 = b1
    x2, y2, h2, hl2, hw2 = b2
    r = math.sqrt(hl1 * hl1 + hw1 * hw1) + math.sqrt(hl2 * hl2 + hw2 * hw2)
    return boxes_overlap_cs((x1, y1, math.cos(h1), math.sin(h1), hl1, hw1),
                            (x2, y2, math.cos(h2), math.sin(h2), hl2, hw2), r)


@njit(cache=True, _nrt=False)
def boxes_overlap_cs(b1, b2, r):
    """:func:`boxes_overlap` of boxes ``(x, y, cos heading, sin heading, half length, half
    width)``, ``r`` the sum of their bounding-circle radii (precomputed once per game)."""
    x1, y1, c1, s1, hl1, hw1 = b1
    x2, y2, c2, s2, hl2, hw2 = b2
    dx, dy = x2 - x1, y2 - y1
    if dx * dx + dy * dy > r * r:
        return False
    for k in range(4):
        if k == 0:
            ax, ay = c1, s1
        elif k == 1:
            ax, ay = -s1, c1
        elif k == 2:
            ax, ay = c2, s2
        else:
            ax, ay = -s2, c2
        d = abs(dx * ax + dy * ay)
        e1 = hl1 * abs(c1 * ax + s1 * ay) + hw1 * abs(-s1 * ax + c1 * ay)
        e2 = hl2 * abs(c2 * ax + s2 * ay) + hw2 * abs(-s2 * ax + c2 * ay)
        if d > e1 + e2:
            return False
    return True


@njit(cache=True)
def clearance(a, b, stride):
    """``[n_a]`` lower bounds on the distance from path a's samples ``lo_a..hi_a`` (arc
    lengths) to any point of path b between ``lo_b`` and ``hi_b``; ``-inf`` outside a's
    window (``a = (pa [2, n_a], ds_a, lo_a, hi_a)``: the path's samples, their spacing
    and the window; ``b`` likewise). Path b is scanned at every ``stride``-th sample: a
    point of b lies within ``ds_b`` of a sample, and a sample within ``stride ds_b / 2``
    of a scanned one, so that much is subtracted (a bound, never an overestimate)."""
    pa, ds_a, lo_a, hi_a = a
    pb, ds_b, lo_b, hi_b = b
    na, nb = pa.shape[1], pb.shape[1]
    out = np.full(na, -np.inf)
    ia0, ia1 = max(0, int(lo_a / ds_a)), min(na - 1, int(hi_a / ds_a) + 1)
    jb0 = max(0, int(lo_b / ds_b) - stride)
    jb1 = min(nb - 1, int(hi_b / ds_b) + stride + 1)
    slack = ds_b * (1.0 + 0.5 * stride)
    for i in range(ia0, ia1 + 1):
        best = np.inf
        for j in range(jb0, jb1 + 1, stride):
            dx, dy = pa[0, i] - pb[0, j], pa[1, i] - pb[1, j]
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
        dx, dy = pa[0, i] - pb[0, jb1], pa[1, i] - pb[1, jb1]
        best = min(best, dx * dx + dy * dy)
        out[i] = math.sqrt(best) - slack
    return out


@njit(cache=True, _nrt=False)
def _clear_of(clear, ds, s0, s1, r):
    i0 = int(s0 / ds)
    return clear[i0] - (s1 - i0 * ds) > r


@njit(cache=True, inline="always", _nrt=False)
def pair_clear(g, i, j, step, dt, substeps):
    """Agents i and j of the game ``g`` (:class:`planner.game.GameArrays`) stay clear of
    each other over one step of ``dt`` at ``substeps`` sub-steps; ``step = (s, v, a,
    s1)``: the agents' arc lengths and speeds at the step's start, accelerations and
    arc lengths at its end (``[M]`` each; both still on their paths, which
    :func:`agent_clear` checks)."""
    s, v, a, s1 = step
    r = g.radius[i] + g.radius[j]
    ds_a, ds_b = g.ds[i], g.ds[j]
    sA, sB, sa1, sb1 = s[i], s[j], s1[i], s1[j]
    if _clear_of(g.clear[i, j], ds_a, sA, sa1, r) or _clear_of(g.clear[j, i], ds_b, sB, sb1, r):
        return True
    pa, pb = g.path[i], g.path[j]
    hl_a, hw_a, hl_b, hw_b = g.hl[i], g.hw[i], g.hl[j], g.hw[j]
    xa, ya, ca, sna = pose_cs(pa, ds_a, sA)
    xb, yb, cb, snb = pose_cs(pb, ds_b, sB)
    reach = r + (sa1 - sA) + (sb1 - sB)
    dx, dy = xa - xb, ya - yb
    if dx * dx + dy * dy > reach * reach:
        return True
    if boxes_overlap_cs((xa, ya, ca, sna, hl_a, hw_a), (xb, yb, cb, snb, hl_b, hw_b), r):
        return False
    va, vb, aa, ab, vmax_a, vmax_b = v[i], v[j], a[i], a[j], g.vmax[i], g.vmax[j]
    for k in range(1, substeps + 1):
        tau = dt * k / substeps
        sa, _ = advance(sA, va, aa, tau, vmax_a)
        sb, _ = advance(sB, vb, ab, tau, vmax_b)
        xa, ya, ca, sna = pose_cs(pa, ds_a, sa)
        xb, yb, cb, snb = pose_cs(pb, ds_b, sb)
        if boxes_overlap_cs((xa, ya, ca, sna, hl_a, hw_a), (xb, yb, cb, snb, hl_b, hw_b), r):
            return False
        left = r + (sa1 - sa) + (sb1 - sb)
        dx, dy = xa - xb, ya - yb
        if dx * dx + dy * dy > left * left:
            return True
    return True


@njit(cache=True, inline="always", _nrt=False)
def start_limit(g, i):
    """Agent i's limit at the game's start: its owed stop point, else its path end."""
    return min(g.length[i], g.stop[i])


@njit(cache=True, inline="always", _nrt=False)
def limit_after(g, i, lim, s1, v1):
    """Agent i's limit after a step that ends at ``(s1, v1)`` from the limit ``lim``: its
    path end once it has stopped for its stop line (see the module docstring)."""
    if v1 <= STOP_SPEED_MPS and s1 >= g.stop[i] - STOP_ZONE_M:
        return g.length[i]
    return lim


@njit(cache=True, inline="always", _nrt=False)
def envelope_at(g, i, s, inv, last):
    """Agent i's speed envelope at arc length ``s``: the lesser of the two samples about
    it (``inv``: 1 / its sample spacing, ``last``: the last sample), never above the
    envelope between them (:mod:`planner.game.curves` shifts the start's braking curve
    one sample on for this)."""
    k = min(int(s * inv), last)
    e0, e1 = g.envelope[i, k], g.envelope[i, min(k + 1, last)]
    return e0 if e0 < e1 else e1


@njit(cache=True, inline="always", _nrt=False)
def under_envelope(g, i, move, dt, substeps):
    """Agent i's step ``move = (s0, v0, a, s1, v1)``, from ``(s0, v0)`` at acceleration
    ``a`` to ``(s1, v1)``, no faster than its speed envelope
    (:mod:`planner.game.curves`, :func:`envelope_at`) at the step's end and its
    sub-steps. Quick where the step's top speed is at most the envelope's least value
    anywhere (``vfloor``) or within a step's reach of ``s0`` (``ahead``)."""
    s0, v0, a, s1, v1 = move
    top = v1 if v1 > v0 else v0
    if top <= g.vfloor[i]:
        return True
    last = g.envelope.shape[1] - 1
    inv = 1.0 / g.ds[i]
    if top <= g.ahead[i, min(int(s0 * inv), last)]:
        return True
    if v1 > envelope_at(g, i, s1, inv, last):
        return False
    for k in range(1, substeps):
        sk, vk = advance(s0, v0, a, dt * k / substeps, g.vmax[i])
        if vk > envelope_at(g, i, sk, inv, last):
            return False
    return True


@njit(cache=True, inline="always", _nrt=False)
def within_limit(g, i, move, lim, dt, substeps):
    """Agent i's step ``move = (s0, v0, a, s1, v1)`` within its limit ``lim`` and its
    speed envelope (:func:`under_envelope`): not past the limit, and,
    where it is an owed stop point, still able to stop before it at ``STOP_DECEL_MPS2``
    (``s1 + v1^2 / (2 b) <= lim``; a state that can no longer stop is a line run
    through, only later than the horizon shows)."""
    if not under_envelope(g, i, move, dt, substeps):
        return False
    s1, v1 = move[3], move[4]
    if lim < g.length[i]:
        return s1 + v1 * v1 * HALF_INV_DECEL <= lim
    return s1 <= lim


@njit(cache=True, inline="always", _nrt=False)
def agent_clear(g, t, i, step, dt, substeps):
    """Agent i still on its path at the end of step ``t`` and clear of the game's
    traffic over it (arguments as :func:`pair_clear`; its stop line is the caller's,
    :func:`move_clear`)."""
    s, v, a, s1 = step
    if s1[i] > g.length[i]:
        return False
    return traffic_clear(g, i, t, (s[i], v[i], a[i]), dt, substeps)


@njit(cache=True, inline="always", _nrt=False)
def step_clear(g, t, k, step, dt, substeps):
    """What agent k's step-t action decides once agents ``0..k`` have chosen theirs: its
    own constraints (:func:`agent_clear`) and its pairs with each of ``0..k-1``
    (:func:`pair_clear`). Checking every k of a joint step checks the whole step."""
    if not agent_clear(g, t, k, step, dt, substeps):
        return False
    for i in range(k):
        if not pair_clear(g, i, k, step, dt, substeps):
            return False
    return True


@njit(cache=True, inline="always", _nrt=False)
def move_clear(g, t, k, step, v1, lim, dt, substeps):
    """:func:`step_clear` and agent k's limit ``lim`` (its owed stop point, else its path
    end; ``v1``: its speed at the step's end, :func:`within_limit`) tested first."""
    s, v, a, s1 = step
    if not within_limit(g, k, (s[k], v[k], a[k], s1[k], v1), lim, dt, substeps):
        return False
    return others_clear(g, t, k, step, dt, substeps)


@njit(cache=True, inline="always", _nrt=False)
def others_clear(g, t, k, step, dt, substeps):
    """:func:`step_clear` where agent k has something to check (an earlier mover, or
    traffic in step t); agent 0 alone in its step has nothing (a caller that has tested
    the limit already, the roll-out, calls this instead of :func:`move_clear`)."""
    if k == 0 and g.traffic.count[0, t] == 0:
        return True
    return step_clear(g, t, k, step, dt, substeps)


@njit(cache=True, inline="always", _nrt=False)
def traffic_clear(g, agent, t, move, dt, substeps):
    """Whether the game's planned agent ``agent`` (its path, speed limit, grown half sizes
    and bounding radius in ``g``) moving as ``move = (s, v, a)``, from ``(s, v)`` at
    acceleration ``a``, in step ``t`` stays clear of the traffic at the step's sub-steps
    (:mod:`planner.game.traffic`: culled by arc-length intervals; an overlap from behind does
    not count)."""
    tr = g.traffic
    n = tr.count[agent, t]
    if n == 0:
        return True
    path, ds, vmax, hl, hw = g.path[agent], g.ds[agent], g.vmax[agent], g.hl[agent], g.hw[agent]
    ra = g.radius[agent]
    s, v, a = move
    s1, _ = advance(s, v, a, dt, vmax)
    base = t * substeps
    for m in range(n):
        if s1 < tr.lo[agent, t, m] or s > tr.hi[agent, t, m]:
            continue
        i = tr.near[agent, t, m]
        hl_t, hw_t, r = tr.half[i, 0], tr.half[i, 1], ra + tr.radius[i]
        for k in range(1, substeps + 1):
            sk, _ = advance(s, v, a, dt * k / substeps, vmax)
            x, y, c, sn = pose_cs(path, ds, sk)
            q = tr.pose[i, base + k]
            if boxes_overlap_cs((x, y, c, sn, hl, hw), (q[0], q[1], q[2], q[3], hl_t, hw_t), r):
                if (q[0] - x) * c + (q[1] - y) * sn >= -hl:  # not run into from behind
                    return False
    return True
