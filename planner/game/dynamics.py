"""Compiled motion primitives: longitudinal motion and poses along a reference path.

All functions are ``numba.njit(cache=True)`` and callable from Python as well.

* Motion along a path under constant acceleration ``a`` for ``tau`` seconds, with the
  speed kept in ``[0, vmax]`` exactly (a vehicle that brakes to a stop stays stopped; one
  that reaches ``vmax`` cruises).
* Paths are resampled uniformly (spacing ``ds``) into ``[5, n]`` arrays: x, y, segment
  heading and its cosine and sine; a pose is a linear interpolation.

Collision and the path constraints are in :mod:`planner.game.safety`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, _nrt=False)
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


@njit(cache=True, _nrt=False)
def _locate(n, ds, s):
    """Segment index and weight of arc length ``s`` on ``n`` points ``ds`` apart (clamped)."""
    f = s / ds
    if f <= 0.0:
        return 0, 0.0
    i = int(f)
    if i >= n - 1:
        return n - 2, 1.0
    return i, f - i


@njit(cache=True, _nrt=False)
def pose(p, ds, s):
    """``(x, y, heading)`` at arc length ``s`` on a ``[5, n]`` uniform path (clamped)."""
    i, w = _locate(p.shape[1], ds, s)
    return p[0, i] * (1.0 - w) + p[0, i + 1] * w, p[1, i] * (1.0 - w) + p[1, i + 1] * w, p[2, i]


@njit(cache=True, _nrt=False)
def pose_cs(p, ds, s):
    """``(x, y, cos heading, sin heading)`` at ``s`` on a ``[5, n]`` uniform path."""
    i, w = _locate(p.shape[1], ds, s)
    return p[0, i] * (1.0 - w) + p[0, i + 1] * w, p[1, i] * (1.0 - w) + p[1, i + 1] * w, \
        p[3, i], p[4, i]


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
