"""What a closed loop records and how its outcome is judged.

* :class:`Recorder` collects one row per simulation step (states, poses, the ego's
  estimates and evidence weights, its inferred and predicted trajectory of opponent 1,
  the step timings) and turns them into a :class:`SimResult` (the pair's and the
  group's, M agents).
* :class:`Outcome` detects, step by step, a collision of any two true boxes, the order
  through the interaction points, a stop line passed without stopping, and when the
  loop is over (the duration, or a path's end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from data.rules import stopped_at

from ..game.config import BELIEF_TOL, PlannerConfig
from ..game.safety import boxes_overlap

TIMINGS = ("ego_step_ms", "opponent_step_ms", "inference_ms")


@dataclass(frozen=True, kw_only=True)
class TrafficRecord:
    """The replayed traffic a loop saw (keywords only, none by default):
    ``traffic_ids [V]``, ``traffic_size [V, 2]`` (length, width), ``traffic_xy [n, V, 2]``
    / ``traffic_heading [n, V]`` (NaN where absent) and ``traffic_near`` (per decision
    step, the ids within reach of the ego's plan); :func:`traffic_fields` fills it."""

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
    """One closed loop of M planned vehicles (the pair: M = 2, ego first), per step ``t
    [n]``: the states of :class:`LoopStates`; ``estimates [n, M - 1]`` (the ego's
    estimate of each opponent's gamma); ``gammas [M]`` (the truth); ``inferred_xy [n, N,
    2]`` (opponent 1's positions at the planning steps in the ego's joint plan) and
    ``predicted_xy [n, N, 2]`` (the most probable mode of the ego's heuristic about it),
    NaN where there is none (the last step); ``collision`` (of any two planned cars'
    true boxes), ``min_distance_m`` (over pairs), ``order`` (agents in the order they
    reached their interaction points, ``s_ip [M]`` m; those that did not are left out),
    ``stop_violations`` (stop lines a planned car passed without stopping), ``evidence
    [n, M - 1]`` (the weight ``kappa lambda`` each observation *after* step
    k got, NaN at the last step); ``timing``: per decision step (``[n - 1]`` each) the
    wall milliseconds of the loop's :data:`TIMINGS` (the pair) or ``step_ms`` (a
    group: all plans and inference). The replayed traffic (:mod:`planner.loop.
    loop_traffic`) as in :class:`TrafficRecord`, and ``traffic_outcome``
    (``traffic_collisions``, ``traffic_collisions_at_fault``, ``traffic_hit``,
    ``traffic_contacts``)."""

    estimates: np.ndarray
    gammas: tuple
    inferred_xy: np.ndarray
    predicted_xy: np.ndarray
    collision: bool
    min_distance_m: float
    order: tuple
    s_ip: tuple
    stop_violations: int = 0
    evidence: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))
    timing: dict = field(default_factory=dict)
    traffic_outcome: dict = field(default_factory=dict)

    @property
    def gamma_estimate(self) -> np.ndarray:
        """``[n]``: the ego's estimate of opponent 1 (the pair's opponent)."""
        return self.estimates[:, 0]

    @property
    def gamma_ego(self) -> float:
        return self.gammas[0]

    @property
    def gamma_opponent(self) -> float:
        return self.gammas[1]

    @property
    def first_through(self) -> str:
        """``ego``, ``opponent`` (any other agent) or ``none``: who reached its
        interaction point first."""
        return "none" if not self.order else ("ego" if self.order[0] == 0 else "opponent")

    def converged_at_s(self, tol: float = BELIEF_TOL, j: int = 1) -> float | None:
        """First time from which the estimate of opponent ``j`` (agent index, 1 the
        pair's opponent) stays within ``tol`` of the truth."""
        return converged_at(self.t, self.estimates[:, j - 1], self.gammas[j], tol)

    def record_until(self, k: int) -> dict:
        """The states of steps ``0..k`` in the :class:`Recorder`'s ``rec`` layout (the
        fields a :class:`planner.loop.skeleton.LoopHeuristic`'s predictor reads), as the
        loop held them at step ``k``."""
        return {"t": list(self.t[:k + 1]), "s": self.s[:k + 1], "v": self.v[:k + 1],
                "xy": self.xy[:k + 1], "heading": self.heading[:k + 1]}

    def max_lateral_accel(self, paths) -> float:
        """m/s^2: the most lateral acceleration ``v^2 |kappa(s)|`` any planned car pulled
        at any step, ``kappa`` the curvature of its path (``paths [M]``,
        :class:`data.refpath.ReferencePath`; the game's estimator, :mod:`planner.game.
        curves`)."""
        return max(float(np.max(self.v[:, i] ** 2 * np.abs(p.curvature(self.s[:, i]))))
                   for i, p in enumerate(paths))

    def timing_summary(self) -> dict:
        """``{name: {"median", "p99"}}`` in ms for each timing (empty loops: None)."""
        out = {}
        for name, ms in self.timing.items():
            ms = np.asarray(ms, dtype=float)
            out[name] = ({"median": round(float(np.median(ms)), 3),
                          "p99": round(float(np.percentile(ms, 99)), 3)} if len(ms) else None)
        return out

    def joint_errors(self, stride: int) -> dict:
        """The ego's planner as a joint predictor in the loop: distances ``[K, N]``
        between opponent 1's actual positions ``stride * j`` steps later (j = 1..N) and
        the ``inferred`` / ``predicted`` ones, over the K steps whose whole horizon was
        simulated and that had a prediction."""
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
    return round(float(t[0 if len(bad) == 0 else bad[-1] + 1]), 3)  # 2.4, not 2.4000000000000004


def loop_joint(res: SimResult, cfg: PlannerConfig, sim) -> dict:
    """``{"inferred" | "prediction": {"ADE", "FDE"} or None}``: the means over the loop of
    :meth:`SimResult.joint_errors` (``None`` when no step's horizon was simulated)."""
    d = res.joint_errors(int(round(cfg.dt / sim.sim_dt)))
    return {k: {"ADE": round(float(v.mean()), 4), "FDE": round(float(v[:, -1].mean()), 4)}
            if len(v) else None for k, v in d.items()}


def stop_owed(stop_s: float, s: float, v: float) -> tuple[float, bool]:
    """One step of a car's owed stop (:mod:`planner.game.safety`'s rule) at its state
    ``(s, v)``: ``(the stop point still owed, inf once stopped or passed; whether the car
    just passed it without stopping)``."""
    if s > stop_s:
        return math.inf, True
    if stopped_at(stop_s, s, v):
        return math.inf, False
    return stop_s, False


def owed_at(stop_s: float, s: np.ndarray, v: np.ndarray) -> float:
    """The stop point a car that owed ``stop_s`` at a loop's start still owes after the
    states ``s [k + 1]``, ``v [k + 1]`` (inf: none), as :class:`Outcome` carries it."""
    for sk, vk in zip(s, v):
        stop_s, _ = stop_owed(stop_s, float(sk), float(vk))
    return stop_s


class Outcome:
    """Collisions of any two planned cars, the order through the interaction points,
    the stops each car owes and the stop lines passed without stopping
    (``stop_violations``), and the end of the loop (its duration, or any path's end)."""

    def __init__(self, sizes, s_ip, path_lengths, steps: int, stops=None) -> None:
        self.half = [(length / 2, width / 2) for length, width in sizes]
        self.s_ip, self.lengths, self.steps = tuple(s_ip), path_lengths, steps
        self.collision, self.reached = False, {}
        self.owed = [math.inf] * len(sizes) if stops is None else [float(x) for x in stops]
        self.stop_violations = 0
        self.judged = [True] * len(sizes)  # whose stops count (a replayed human's do not)

    @property
    def order(self) -> tuple:
        """The agents that reached their interaction points, by step (ties: index)."""
        return tuple(sorted(self.reached, key=lambda i: (self.reached[i], i)))

    def observe(self, k: int, st: np.ndarray, poses) -> bool:
        """Updates the outcome with step ``k``'s state ``[M, 2]`` and poses ``[(x, y,
        h)] x M``; returns whether the loop ends here."""
        m = len(st)
        for i in range(m):
            self.owed[i], passed = stop_owed(self.owed[i], float(st[i, 0]), float(st[i, 1]))
            self.stop_violations += passed and self.judged[i]
            if i not in self.reached and st[i, 0] >= self.s_ip[i]:
                self.reached[i] = k
            for j in range(i):
                self.collision |= boxes_overlap((*poses[j], *self.half[j]),
                                                (*poses[i], *self.half[i]))
        return k == self.steps or any(st[i, 0] >= self.lengths[i] - 1 for i in range(m))


class Recorder:
    """The loop's rows; ``rec`` (lists ``t``, ``s``, ``v``, ``xy``, ``heading``) is what a
    learned heuristic reads as the history so far; ``timings``: the names of the step
    timings the loop reports."""

    def __init__(self, horizon: int, timings=TIMINGS) -> None:
        self.rec = {k: [] for k in ("t", "s", "v", "a", "xy", "heading", "estimates",
                                    "inferred", "predicted", "evidence")}
        self.timing = {k: [] for k in timings}
        self.none = np.full((horizon, 2), np.nan)
        self.near = []

    def state(self, t: float, st: np.ndarray, poses, estimates) -> None:
        """Step ``t``'s state ``[M, 2]``, poses ``[(x, y, h)] x M`` and the ego's
        estimates ``[M - 1]``."""
        r = self.rec
        r["t"].append(t)
        r["s"].append(st[:, 0].copy())
        r["v"].append(st[:, 1].copy())
        r["xy"].append([p[:2] for p in poses])
        r["heading"].append([p[2] for p in poses])
        r["estimates"].append(list(estimates))

    def decision(self, actions, inferred, predicted, ms: dict, near=()) -> None:
        self.near.append(tuple(near))
        self.rec["a"].append(actions)
        self.rec["inferred"].append(inferred)
        self.rec["predicted"].append(self.none if predicted is None else predicted)
        for k in self.timing:
            self.timing[k].append(ms[k])

    def evidence(self, weights) -> None:
        self.rec["evidence"].append(list(weights))

    def result(self, gammas, outcome: Outcome, world=None) -> SimResult:
        r = self.rec
        n, m = len(r["t"]), len(gammas)
        xy = np.asarray(r["xy"], dtype=float)
        dist = min(float(np.hypot(*(xy[:, i] - xy[:, j]).T).min())
                   for i in range(m) for j in range(i))
        pad = [self.none] * (n - len(r["inferred"]))
        acts = r["a"] + [[0.0] * m] * (n - len(r["a"]))
        ev = r["evidence"] + [[np.nan] * (m - 1)] * (n - len(r["evidence"]))
        return SimResult(np.asarray(r["t"]), np.asarray(r["s"]), np.asarray(r["v"]),
                         np.asarray(acts, dtype=float), xy, np.asarray(r["heading"]),
                         np.asarray(r["estimates"], dtype=float).reshape(n, m - 1),
                         tuple(gammas), np.asarray(r["inferred"] + pad),
                         np.asarray(r["predicted"] + pad), outcome.collision, dist,
                         outcome.order, outcome.s_ip, outcome.stop_violations,
                         np.asarray(ev, dtype=float).reshape(n, m - 1),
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
