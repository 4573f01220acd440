"""Reference paths: polylines with arc length, and longitudinal states along them.

A :class:`ReferencePath` maps arc length ``s`` to a pose ``(x, y, heading)`` by linear
interpolation between vertices, and a world point to ``(s, d)`` by projection onto the
nearest segment (``d`` > 0 to the left of the direction of travel).

Paths are built from a vehicle's recorded positions (:func:`path_from_positions`): points
closer than ``min_step_m`` to the last kept one are dropped (a standing vehicle jitters in
place), the rest is resampled every ``spacing_m`` metres of arc length, smoothed with a
Gaussian of ``smooth_m`` metres along the arc (end points kept), and resampled again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import DataError

# a car's body turns over about its length: curvature is measured over a 4 m chord
CURVATURE_WINDOW_M = 2.0


@dataclass(frozen=True)
class ReferencePath:
    """A polyline ``points [n, 2]`` (n >= 2, no zero-length segments) with arc length."""

    points: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
            raise DataError(f"a reference path needs points [n>=2, 2], got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise DataError("reference path points must be finite")
        seg = np.hypot(*np.diff(p, axis=0).T)
        if np.any(seg <= 1e-9):
            raise DataError("reference path has a zero-length segment")
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "_s", np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def s(self) -> np.ndarray:
        """Arc length at each vertex ``[n]``."""
        return self._s

    @property
    def length(self) -> float:
        return float(self._s[-1])

    def xy(self, s) -> np.ndarray:
        """Positions ``[..., 2]`` at arc lengths ``s [...]`` (clamped to the path)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        x = np.interp(s, self._s, self.points[:, 0])
        y = np.interp(s, self._s, self.points[:, 1])
        return np.stack([x, y], axis=-1)

    def heading(self, s) -> np.ndarray:
        """Heading (rad) of the segment containing each ``s`` ``[...]``."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        i = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._s) - 2)
        d = self.points[i + 1] - self.points[i]
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature(self, s, window_m: float = CURVATURE_WINDOW_M) -> np.ndarray:
        """Curvature (1/m, > 0 turning left) at arc lengths ``s [...]``: that of the circle
        through the path's points at ``s - w``, ``s`` and ``s + w`` (clamped to the path,
        ``w = window_m``; the Menger curvature ``2 (b - a) x (c - a) / (|b - a| |c - b|
        |c - a|)``): a car body's turn, not a vertex's kink; 0 on a straight."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        a = self.xy(np.clip(s - window_m, 0.0, self.length))
        b = self.xy(s)
        c = self.xy(np.clip(s + window_m, 0.0, self.length))
        ab, bc, ac = b - a, c - b, c - a
        cross = ab[..., 0] * ac[..., 1] - ab[..., 1] * ac[..., 0]
        den = np.linalg.norm(ab, axis=-1) * np.linalg.norm(bc, axis=-1) * \
            np.linalg.norm(ac, axis=-1)
        return np.where(den > 1e-12, 2.0 * cross / np.where(den > 1e-12, den, 1.0), 0.0)

    def pose(self, s) -> np.ndarray:
        """``[..., 3]`` of (x, y, heading) at ``s``."""
        return np.concatenate([self.xy(s), self.heading(s)[..., None]], axis=-1)

    def project(self, xy, s_hint=None, window_m: float | None = None):
        """Projects points ``[..., 2]`` to ``(s [...], d [...])``.

        With ``s_hint`` (same leading shape) only segments within ``window_m`` of the hint
        are considered, which keeps projections on the right lap of a path that passes
        near itself.
        """
        q = np.asarray(xy, dtype=np.float64)
        flat = q.reshape(-1, 2)
        if s_hint is None:
            s, d = self._project(flat, 0, len(self._s) - 1, None, 0.0)
        else:
            hint = np.asarray(s_hint, dtype=np.float64).reshape(-1)
            w = 5.0 if window_m is None else window_m
            # only the segments that can be inside some point's window (the rest would be
            # masked out below anyway; hi > lo always); all of them when a point has none
            # in its window
            lo = max(0, int(np.searchsorted(self._s, hint.min() - w, "right")) - 2)
            hi = min(len(self._s) - 1, int(np.searchsorted(self._s, hint.max() + w)) + 1)
            s, d = self._project(flat, lo, hi, hint, w)
            if not np.all(np.isfinite(d)):
                s, d = self._project(flat, 0, len(self._s) - 1, hint, w)
        return s.reshape(q.shape[:-1]), d.reshape(q.shape[:-1])

    def _project(self, flat, lo: int, hi: int, hint, w: float):
        """Nearest-segment projection of ``flat [m, 2]`` onto segments ``lo..hi-1``
        (those whose midpoint is farther than ``w`` + half their length from the point's
        ``hint`` excluded; ``d`` is inf where none is left)."""
        a, b = self.points[lo:hi], self.points[lo + 1:hi + 1]
        ab = b - a
        seg_len2 = np.einsum("ij,ij->i", ab, ab)
        ap = flat[:, None, :] - a[None]
        u = np.clip(np.einsum("mij,ij->mi", ap, ab) / seg_len2, 0.0, 1.0)
        foot = a[None] + u[..., None] * ab[None]
        dist2 = np.einsum("mij,mij->mi", flat[:, None] - foot, flat[:, None] - foot)
        if hint is not None:
            seg_mid = 0.5 * (self._s[lo:hi] + self._s[lo + 1:hi + 1])
            far = np.abs(seg_mid[None] - hint[:, None]) > w + 0.5 * np.sqrt(seg_len2)[None]
            dist2 = np.where(far, np.inf, dist2)
        k = np.argmin(dist2, axis=1)
        rows = np.arange(len(flat))
        s = self._s[lo + k] + u[rows, k] * np.sqrt(seg_len2[k])
        rel = flat - foot[rows, k]
        cross = ab[k, 0] * rel[:, 1] - ab[k, 1] * rel[:, 0]
        d = np.sign(cross) * np.sqrt(dist2[rows, k])
        return s, d

    def resampled(self, spacing_m: float) -> np.ndarray:
        """Points ``[m, 2]`` every ``spacing_m`` of arc length, both ends included."""
        n = max(2, int(np.ceil(self.length / spacing_m)) + 1)
        return self.xy(np.linspace(0.0, self.length, n))


def _drop_close(xy: np.ndarray, min_step_m: float) -> np.ndarray:
    kept = [xy[0]]
    for p in xy[1:]:
        if np.hypot(*(p - kept[-1])) >= min_step_m:
            kept.append(p)
    return np.asarray(kept)


def _gaussian_smooth(points: np.ndarray, sigma_pts: float) -> np.ndarray:
    if sigma_pts <= 0 or len(points) < 5:
        return points
    r = int(np.ceil(3 * sigma_pts))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_pts) ** 2)
    k /= k.sum()
    # Reflect about the end points (point reflection) so ends stay put and keep direction.
    head = 2 * points[0] - points[r:0:-1]
    tail = 2 * points[-1] - points[-2:-r - 2:-1]
    padded = np.concatenate([head, points, tail])
    out = np.stack([np.convolve(padded[:, j], k, mode="valid") for j in range(2)], axis=1)
    return out


def path_from_positions(xy, spacing_m: float = 0.5, smooth_m: float = 1.0,
                        min_step_m: float = 0.2) -> ReferencePath:
    """A smoothed, uniformly resampled path through recorded positions ``xy [n, 2]``.

    Raises :class:`DataError` when the vehicle moves less than ``2 * spacing_m``.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2:
        raise DataError(f"positions must be [n>=2, 2], got {xy.shape}")
    pts = _drop_close(xy, min_step_m)
    if len(pts) < 2 or np.sum(np.hypot(*np.diff(pts, axis=0).T)) < 2 * spacing_m:
        raise DataError("the vehicle barely moves: no reference path can be built")
    raw = ReferencePath(pts).resampled(spacing_m)
    smooth = _gaussian_smooth(raw, smooth_m / spacing_m)
    keep = np.concatenate([[True], np.hypot(*np.diff(smooth, axis=0).T) > 1e-6])
    return ReferencePath(ReferencePath(smooth[keep]).resampled(spacing_m))


def longitudinal_states(path: ReferencePath, xy, vxy, window_m: float = 6.0):
    """Longitudinal states of a recorded trajectory along ``path``.

    ``xy [n, 2]``, ``vxy [n, 2]`` in recording order (10 Hz). Returns ``s [n]`` (each
    projection searched near the previous one, so a path passing near itself is
    followed lap by lap) and ``v [n]``, the velocity's component along the path tangent,
    clipped at 0 (the planner's state space is ``v >= 0``).
    """
    xy = np.asarray(xy, dtype=np.float64)
    vxy = np.asarray(vxy, dtype=np.float64)
    s = np.empty(len(xy))
    s[0] = path.project(xy[0])[0]
    verts = path.s
    for i in range(1, len(xy)):
        a = max(0, int(np.searchsorted(verts, s[i - 1] - window_m)) - 1)
        b = min(len(verts), int(np.searchsorted(verts, s[i - 1] + window_m)) + 1)
        local = ReferencePath(path.points[a:b]) if b - a >= 2 else path
        s[i] = local.project(xy[i])[0] + (verts[a] if local is not path else 0.0)
    h = path.heading(s)
    v = vxy[:, 0] * np.cos(h) + vxy[:, 1] * np.sin(h)
    return s, np.maximum(v, 0.0)
