"""What a closed loop records and how its outcome is judged.

* :class:`Recorder` collects one row per simulation step (states, poses, the ego's
  estimate and evidence weight, its inferred and predicted opponent trajectories, the
  step timings) and turns them into a :class:`SimResult`.
* :class:`Outcome` detects, step by step, a collision of the true boxes, who reached its
  interaction point first, and when the loop is over (the duration, or a path's end).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..game.config import BELIEF_TOL, PlannerConfig
from ..game.safety import boxes_overlap

TIMINGS = ("ego_step_ms", "opponent_step_ms", "inference_ms")


@dataclass(frozen=True, kw_only=True)
class TrafficRecord:
    """The replayed traffic a loop saw (keywords only, none by default):
    ``traffic_ids [V]``, ``traffic_size [V, 2]`` (length, width), ``traffic_xy [n, V, 2]``
    / ``traffic_heading [n, V]`` (NaN where absent) and ``traffic_near`` (per decision
    step, the ids within reach of the ego's plan); the pair's and the group's results
    both carry it (:func:`traffic_fields` fills it)."""

    traffic_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    traffic_size: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    traffic_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    traffic_heading: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    traffic_near: tuple = ()


@dataclass(frozen=True)
class LoopStates(TrafficRecord):
    """What every closed loop records per step for its M planned vehicles (M = 2 for
    the pair, ego first): ``t [n]``; ``s``, ``v``, ``a [n, M]`` (arc length, speed, the
    acceleration applied in the step); ``xy [n, M, 2]``; ``heading [n, M]``; and the
    replayed traffic (:class:`TrafficRecord`)."""

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    xy: np.ndarray
    heading: np.ndarray


@dataclass(frozen=True)
class SimResult(LoopStates):
    """Per step ``t [n]``; ``s, v, a [n, 2]`` (ego, opponent); ``xy [n, 2, 2]``;
    ``heading [n, 2]``; ``gamma_estimate [n]`` (the ego's estimate of the opponent);
    ``inferred_xy [n, N, 2]`` (the opponent's positions at the planning steps in the
    ego's joint plan) and ``predicted_xy [n, N, 2]`` (the most probable mode of the ego's
    heuristic about the opponent), NaN where there is none (the last step); ``evidence
    [n]`` (the weight ``kappa lambda`` the observation *after* step k got, NaN at the
    last step); ``timing``: per decision step (``[n - 1]`` each) the wall milliseconds
    of the ego's step (its heuristic, plan and inference), the opponent's step (its
    heuristic and plan) and the ego's inference alone. The replayed traffic
    (:mod:`planner.loop.loop_traffic`) as in :class:`TrafficRecord`, and ``traffic_outcome``
    (``traffic_collisions``, ``traffic_collisions_at_fault``, ``traffic_hit``,
    ``traffic_contacts``)."""

    gamma_estimate: np.ndarray
    inferred_xy: np.ndarray
    predicted_xy: np.ndarray
    gamma_ego: float
    gamma_opponent: float
    collision: bool
    min_distance_m: float
    first_through: str
    s_ip: tuple[float, float]
    evidence: np.ndarray = field(default_factory=lambda: np.zeros(0))
    timing: dict = field(default_factory=dict)
    traffic_outcome: dict = field(default_factory=dict)

    def converged_at_s(self, tol: float = BELIEF_TOL) -> float | None:
        """First time from which the estimate stays within ``tol`` of the truth."""
        return converged_at(self.t, self.gamma_estimate, self.gamma_opponent, tol)

    def record_until(self, k: int) -> dict:
        """The states of steps ``0..k`` in the :class:`Recorder`'s ``rec`` layout (the
        fields a :class:`planner.loop.closed_loop.Predictor` reads), as the loop held them
        at step ``k``."""
        return {"t": list(self.t[:k + 1]), "s": self.s[:k + 1], "v": self.v[:k + 1],
                "xy": self.xy[:k + 1], "heading": self.heading[:k + 1]}

    def timing_summary(self) -> dict:
        """``{name: {"median", "p99"}}`` in ms for :data:`TIMINGS` (empty loops: None)."""
        out = {}
        for name in TIMINGS:
            ms = np.asarray(self.timing.get(name, []), dtype=float)
            out[name] = ({"median": round(float(np.median(ms)), 3),
                          "p99": round(float(np.percentile(ms, 99)), 3)} if len(ms) else None)
        return out

    def joint_errors(self, stride: int) -> dict:
        """The ego's planner as a joint predictor in the loop: distances ``[K, N]``
        between the opponent's actual positions ``stride * j`` steps later (j = 1..N)
        and the ``inferred`` / ``predicted`` ones, over the K steps whose whole horizon
        was simulated and that had a prediction."""
        n, horizon = self.inferred_xy.shape[:2]
        ks = [k for k in range(n) if k + stride * horizon < len(self.t)
              and np.isfinite(self.inferred_xy[k]).all()
              and np.isfinite(self.predicted_xy[k]).all()]
        out = {}
        for name, arr in (("inferred", self.inferred_xy), ("prediction", self.predicted_xy)):
            d = [np.hypot(*(arr[k] - self.xy[k + stride * np.arange(1, horizon + 1), 1]).T)
                 for k in ks]
            out[name] = np.asarray(d).reshape(len(ks), horizon)
        return out


def converged_at(t: np.ndarray, estimate: np.ndarray, truth: float,
                 tol: float = BELIEF_TOL) -> float | None:
    """The first of the times ``t [n]`` from which ``estimate [n]`` stays within ``tol``
    of ``truth`` (None if it ends outside)."""
    ok = np.abs(estimate - truth) <= tol + 1e-9
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0 if len(bad) == 0 else bad[-1] + 1])


def loop_joint(res: SimResult, cfg: PlannerConfig, sim) -> dict:
    """``{"inferred" | "prediction": {"ADE", "FDE"} or None}``: the means over the loop of
    :meth:`SimResult.joint_errors` (``None`` when no step's horizon was simulated)."""
    d = res.joint_errors(int(round(cfg.dt / sim.sim_dt)))
    return {k: {"ADE": round(float(v.mean()), 4), "FDE": round(float(v[:, -1].mean()), 4)}
            if len(v) else None for k, v in d.items()}


class Outcome:
    """Collision, first through the interaction point, and the end of the loop."""

    def __init__(self, sizes, s_ip: tuple[float, float], path_lengths, steps: int) -> None:
        self.half = [(length / 2, width / 2) for length, width in sizes]
        self.s_ip, self.lengths, self.steps = s_ip, path_lengths, steps
        self.collision, self.first = False, "none"

    def observe(self, k: int, st: np.ndarray, poses) -> bool:
        """Updates the outcome with step ``k``'s state ``[4]`` and poses ``[(x, y, h)] x
        2``; returns whether the loop ends here."""
        if boxes_overlap(*poses[0], *self.half[0], *poses[1], *self.half[1]):
            self.collision = True
        if self.first == "none" and (st[0] >= self.s_ip[0] or st[2] >= self.s_ip[1]):
            self.first = "ego" if st[0] >= self.s_ip[0] else "opponent"
        return (k == self.steps or st[0] >= self.lengths[0] - 1
                or st[2] >= self.lengths[1] - 1)


class Recorder:
    """The loop's rows; ``rec`` (lists ``t``, ``s``, ``v``, ``xy``, ``heading``) is what a
    learned heuristic reads as the history so far."""

    def __init__(self, horizon: int) -> None:
        self.rec = {k: [] for k in ("t", "s", "v", "a", "xy", "heading", "gamma", "inferred",
                                    "predicted", "evidence")}
        self.timing = {k: [] for k in TIMINGS}
        self.none = np.full((horizon, 2), np.nan)
        self.near = []

    def state(self, t: float, st: np.ndarray, poses, estimate: float) -> None:
        r = self.rec
        r["t"].append(t)
        r["s"].append(st[[0, 2]].copy())
        r["v"].append(st[[1, 3]].copy())
        r["xy"].append([p[:2] for p in poses])
        r["heading"].append([p[2] for p in poses])
        r["gamma"].append(estimate)

    def decision(self, actions, inferred, predicted, ms: dict, near=()) -> None:
        self.near.append(tuple(near))
        self.rec["a"].append(actions)
        self.rec["inferred"].append(inferred)
        self.rec["predicted"].append(self.none if predicted is None else predicted)
        for k in TIMINGS:
            self.timing[k].append(ms[k])

    def evidence(self, weight: float) -> None:
        self.rec["evidence"].append(weight)

    def result(self, gammas, outcome: Outcome, world=None) -> SimResult:
        r = self.rec
        n = len(r["t"])
        xy = np.asarray(r["xy"], dtype=float)
        dist = np.hypot(*(xy[:, 0] - xy[:, 1]).T)
        pad = [self.none] * (n - len(r["inferred"]))
        acts = r["a"] + [[0.0, 0.0]] * (n - len(r["a"]))
        ev = r["evidence"] + [np.nan] * (n - len(r["evidence"]))
        return SimResult(np.asarray(r["t"]), np.asarray(r["s"]), np.asarray(r["v"]),
                         np.asarray(acts, dtype=float), xy, np.asarray(r["heading"]),
                         np.asarray(r["gamma"]), np.asarray(r["inferred"] + pad),
                         np.asarray(r["predicted"] + pad), gammas[0], gammas[1],
                         outcome.collision, float(dist.min()), outcome.first,
                         outcome.s_ip, np.asarray(ev, dtype=float),
                         {k: np.asarray(v) for k, v in self.timing.items()},
                         traffic_near=tuple(self.near), **traffic_fields(world, n))


def traffic_fields(world, n: int) -> dict:
    """The :class:`SimResult` traffic fields of a :class:`planner.loop.loop_traffic.
    TrafficWorld` that saw ``n`` steps (none: empty)."""
    if world is None:
        return {}
    obs = world.obstacles
    v = len(obs)
    return {"traffic_ids": np.array([o.vehicle_id for o in obs], int),
            "traffic_size": np.array([(o.length, o.width) for o in obs]).reshape(v, 2),
            "traffic_xy": np.asarray(world.xy, dtype=float).reshape(n, v, 2),
            "traffic_heading": np.asarray(world.heading, dtype=float).reshape(n, v),
            "traffic_outcome": world.summary()}
