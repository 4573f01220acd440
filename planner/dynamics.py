"""Compiled primitives: longitudinal motion, path poses, box collision, confidence ranges.

All functions are ``numba.njit(cache=True)`` and callable from Python as well.

* Motion along a path under constant acceleration ``a`` for ``tau`` seconds, with the
  speed kept in ``[0, vmax]`` exactly (a vehicle that brakes to a stop stays stopped; one
  that reaches ``vmax`` cruises).
* Paths are resampled uniformly (spacing ``ds``) into ``[5, n]`` arrays: x, y, segment
  heading and its cosine and sine; a pose is a linear interpolation.
* Collision: separating-axis test of two oriented boxes grown by a margin, after a cheap
  bounding-circle rejection.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def advance(s, v, a, tau, vmax):
    """State ``(s, v)`` after ``tau`` s at acceleration ``a``, speed clipped to [0, vmax]."""
    v1 = v + a * tau
    if v1 < 0.0:
        t_stop = -v / a if a < 0.0 else 0.0
        return s + 0.5 * v * t_stop, 0.0
    if v1 > vmax:
        t_top = (vmax - v) / a if a > 0.0 and v < vmax else 0.0
        return s + v * t_top + 0.5 * a * t_top * t_top + vmax * (tau - t_top), vmax
    return s + v * tau + 0.5 * a * tau * tau, v1


@njit(cache=True)
def _locate(n, ds, s):
    """Segment index and weight of arc length ``s`` on ``n`` points ``ds`` apart (clamped)."""
    f = s / ds
    if f <= 0.0:
        return 0, 0.0
    i = int(f)
    if i >= n - 1:
        return n - 2, 1.0
    return i, f - i


@njit(cache=True)
def pose(p, ds, s):
    """``(x, y, heading)`` at arc length ``s`` on a ``[5, n]`` uniform path (clamped)."""
    i, w = _locate(p.shape[1], ds, s)
    return p[0, i] * (1.0 - w) + p[0, i + 1] * w, p[1, i] * (1.0 - w) + p[1, i + 1] * w, p[2, i]


@njit(cache=True)
def pose_cs(p, ds, s):
    """``(x, y, cos heading, sin heading)`` at ``s`` on a ``[5, n]`` uniform path."""
    i, w = _locate(p.shape[1], ds, s)
    return p[0, i] * (1.0 - w) + p[0, i + 1] * w, p[1, i] * (1.0 - w) + p[1, i + 1] * w, \
        p[3, i], p[4, i]


@njit(cache=True)
def boxes_overlap(x1, y1, h1, hl1, hw1, x2, y2, h2, hl2, hw2):
    """Whether two oriented boxes (centre, heading, half length, half width) overlap."""
    r = math.sqrt(hl1 * hl1 + hw1 * hw1) + math.sqrt(hl2 * hl2 + hw2 * hw2)
    return boxes_overlap_cs(x1, y1, math.cos(h1), math.sin(h1), hl1, hw1,
                            x2, y2, math.cos(h2), math.sin(h2), hl2, hw2, r)


@njit(cache=True)
def boxes_overlap_cs(x1, y1, c1, s1, hl1, hw1, x2, y2, c2, s2, hl2, hw2, r):
    """:func:`boxes_overlap` with headings as cosine and sine and ``r`` the sum of the two
    bounding-circle radii (precomputed once per game)."""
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
def joint_step_safe(pE, pO, dims, dt, substeps, vmax_e, vmax_o, sE, vE, aE, sO, vO, aO):
    """Collision-free over ``substeps`` sub-steps of ``dt`` and both still on their paths.

    ``pE``/``pO``: ``[5, n]`` (x, y, heading, cos, sin) of each path at spacing
    ``dims[0]``/``dims[1]``;
    ``dims``: ``[ds_e, ds_o, len_e, len_o, half_len_e, half_w_e, half_len_o, half_w_o,
    sum of the two bounding-circle radii]``.
    When the vehicles start the step further apart than their bounding circles plus the
    path length both cover in it (a vehicle moves at most that far), no sub-step can
    collide and the sub-steps are skipped.
    """
    se1, _ = advance(sE, vE, aE, dt, vmax_e)
    so1, _ = advance(sO, vO, aO, dt, vmax_o)
    if se1 > dims[2] or so1 > dims[3]:
        return False
    xe, ye, ce, sne = pose_cs(pE, dims[0], sE)
    xo, yo, co, sno = pose_cs(pO, dims[1], sO)
    reach = dims[8] + (se1 - sE) + (so1 - sO)
    dx, dy = xe - xo, ye - yo
    if dx * dx + dy * dy > reach * reach:
        return True
    if boxes_overlap_cs(xe, ye, ce, sne, dims[4], dims[5], xo, yo, co, sno, dims[6], dims[7],
                        dims[8]):
        return False
    for k in range(1, substeps + 1):
        tau = dt * k / substeps
        se, _ = advance(sE, vE, aE, tau, vmax_e)
        so, _ = advance(sO, vO, aO, tau, vmax_o)
        xe, ye, ce, sne = pose_cs(pE, dims[0], se)
        xo, yo, co, sno = pose_cs(pO, dims[1], so)
        if boxes_overlap_cs(xe, ye, ce, sne, dims[4], dims[5], xo, yo, co, sno, dims[6],
                            dims[7], dims[8]):
            return False
    return True


@njit(cache=True)
def mahalanobis2(d0, d1, inv):
    """``d^T inv d`` for a 2-vector and a flat ``[4]`` inverse covariance."""
    return d0 * (inv[0] * d0 + inv[1] * d1) + d1 * (inv[2] * d0 + inv[3] * d1)


def uniform_path(points: np.ndarray, ds: float = 0.25) -> tuple[np.ndarray, float, float]:
    """Resamples a polyline ``[n, 2]`` every ``ds`` m: ``([5, m] x/y/heading/cos/sin, ds,
    length)``; the heading of point i is that of segment i (the last repeats)."""
    seg = np.hypot(*np.diff(points, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(np.floor(s[-1] / ds)) + 1)
    grid = np.arange(n) * ds
    x, y = np.interp(grid, s, points[:, 0]), np.interp(grid, s, points[:, 1])
    h = np.arctan2(np.diff(y), np.diff(x))
    h = np.concatenate([h, h[-1:]])
    return np.stack([x, y, h, np.cos(h), np.sin(h)]), ds, float(grid[-1])
