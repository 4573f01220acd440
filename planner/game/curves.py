"""A path's speed envelope: the lower speed limit of its turns, with the braking to reach
them (the junctions' need, one rule for every road shape).

On a turn of curvature ``kappa`` (1/m, :meth:`data.refpath.ReferencePath.curvature`) a
car at speed ``v`` pulls the lateral acceleration ``v^2 |kappa|``; the game keeps it at
most ``a_lat`` (:attr:`planner.game.PlannerConfig.lateral_accel_mps2`), so the curve
speed is ``v_c(s) = min(vmax, sqrt(a_lat / |kappa(s)|))``. A car may only be as fast as
it can still brake at ``b`` (:data:`data.rules.STOP_DECEL_MPS2`, the braking the stop
lines assume) to every curve speed ahead:

``E(s) = min_{s' >= s} sqrt(v_c(s')^2 + 2 b (s' - s))``,

computed on the game's uniform samples by one backward pass. A car that starts above its
envelope (a recorded state) is allowed the braking curve from its start, ``sqrt(v0^2 - 2
b (s - s0))``, so that braking at ``b`` is always safe and the game always has a move.
The game tests ``v <= E(s)`` at the end of every step and at its sub-steps, as it tests
the stop line's braking reach (:func:`planner.game.safety.within_limit`), reading the
lesser of the two samples about ``s`` (never above ``E`` between them; the braking curve
is laid one sample on, so that it is never below itself there either)."""

from __future__ import annotations

import math

import numpy as np


def curve_speeds(kappa: np.ndarray, vmax: float, a_lat: float) -> np.ndarray:
    """``v_c [n]`` (m/s): ``min(vmax, sqrt(a_lat / |kappa|))`` for curvatures ``kappa
    [n]`` (1/m); ``vmax`` everywhere where ``a_lat`` is infinite."""
    k = np.abs(np.asarray(kappa, dtype=float))
    if math.isinf(a_lat):
        return np.full(k.shape, float(vmax))
    with np.errstate(divide="ignore"):
        vc = np.sqrt(a_lat / k)
    return np.minimum(vc, float(vmax))


def speed_envelope(kappa: np.ndarray, ds: float, vmax: float, a_lat: float, decel: float,
                   s0: float = 0.0, v0: float = 0.0) -> np.ndarray:
    """``E [n]`` (m/s) on samples every ``ds`` m with curvatures ``kappa [n]``: the curve
    speeds (:func:`curve_speeds`) reached by braking at ``decel`` (m/s^2), and at least the
    braking curve of a car at ``(s0, v0)`` (see the module docstring)."""
    if not (ds > 0 and decel > 0 and a_lat > 0):
        raise ValueError("ds, decel and a_lat must be positive")
    vc2 = curve_speeds(kappa, vmax, a_lat) ** 2
    e2 = vc2.copy()
    step = 2.0 * decel * ds
    for k in range(len(e2) - 2, -1, -1):  # backward: the braking to what lies ahead
        e2[k] = min(vc2[k], e2[k + 1] + step)
    s = np.arange(len(e2)) * ds  # the braking curve laid one sample on, from the sample
    # at or behind s0 (the game reads the lesser of the two samples about a point)
    brake = v0 * v0 - 2.0 * decel * np.maximum(s - ds - s0, 0.0)
    relief = np.where(s + ds > s0, brake, 0.0)
    return np.sqrt(np.maximum(e2, relief))
