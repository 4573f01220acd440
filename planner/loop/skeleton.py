"""The closed loop's skeleton, one for the pair (:mod:`.closed_loop`) and the group of M
agents (:mod:`.group_loop`), and the heuristic vocabulary both use.

**The step.** At every simulation step ``k`` (``dt`` = one recorded frame): the loop's
body records the state ``st [M, 2]`` (arc length m, speed m/s per agent; it says
whether the loop ends there), every agent plans and the ego makes one decision about
each opponent (:meth:`LoopBody.decide`), all agents advance by ``dt`` with their first
planned acceleration, the ego's through its executor (:meth:`LoopParts.executed`;
:func:`planner.game.advance`: the speed held in ``[0, v_max]``), and once ``window``
steps have passed, the opponent ``j``'s speed change over them updates the ego's belief
about ``j`` from the decision made then (:meth:`LoopBody.observe`, Algorithm 3).

**Heuristics** (:class:`LoopHeuristic`, one vocabulary with the CLI: ``learned |
noisy-gt | none``): ``learned`` calls ``predict(who, record) -> Prediction`` (the
composition root's ensemble on the simulated histories); ``noisy-gt`` is the closed-loop
analogue of the paper's noisy ground truth: the other agent's latest plan re-simulated
from its state (:func:`plan_view`), N(0, 0.4^2) m per point, K = 6 (before any plan
exists, constant speed); ``none`` plans without one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from data.prediction import Prediction

from ..game.config import HEURISTICS, PlannerConfig
from ..game.dynamics import advance, pose
from ..game.game import game_arrays
from ..inference.belief import belief
from .loop_traffic import TrafficSeen, TrafficWorld
from .sim_record import Outcome, Recorder


@dataclass(frozen=True)
class LoopHeuristic:
    """Which heuristic the planners use (``kind`` in ``learned | noisy-gt | none``);
    ``predict(who, record) -> Prediction`` is required for ``learned`` and only there
    (``record``: the loop's lists ``t``, ``s``, ``v``, ``xy``, ``heading`` so far)."""

    kind: str = "none"
    predict: Callable | None = None

    def __post_init__(self) -> None:
        if self.kind not in HEURISTICS:
            raise ValueError(f"unknown heuristic {self.kind!r} (choose from "
                             f"{', '.join(HEURISTICS)})")
        if (self.kind == "learned") != (self.predict is not None):
            raise ValueError("a predictor is needed for the learned heuristic, and only there")


def plan_points(g, cfg: PlannerConfig, who: int, st: np.ndarray, actions) -> np.ndarray:
    """``[N, 2]``: agent ``who``'s latest plan ``actions [N]`` re-simulated from its state
    ``st[who]`` on its path in the game ``g`` (constant speed where there is no plan)."""
    s, v = st[who]
    path, ds = g.path_of(who)
    pts = []
    for a in (actions if actions is not None else np.zeros(cfg.horizon)):
        s, v = advance(s, v, a, cfg.dt, g.vmax[who])
        pts.append(pose(path, ds, s)[:2])
    return np.asarray(pts)


def plan_view(g, cfg: PlannerConfig, who: int, st: np.ndarray, actions, t_now: float,
              noise_m: float, rng: np.random.Generator | None = None) -> Prediction:
    """The noisy-GT view of agent ``who``'s plan (:func:`plan_points`): with ``rng`` a
    fresh draw (K = 6, N(0, noise_m^2) m per point); without, the view's expectation,
    one mode on the plan with the noise's covariance (what another agent can know of
    the draw someone else sees: it differs from that draw by the noise's variance once,
    a fresh draw of its own by twice)."""
    pts = plan_points(g, cfg, who, st, actions)
    if rng is not None:
        return Prediction.from_ground_truth(pts, cfg.dt, t_now, who, rng, 6, noise_m)
    covs = np.broadcast_to(np.eye(2) * noise_m ** 2, (1, len(pts), 2, 2)).copy()
    return Prediction(pts[None], np.ones(1), covs, cfg.dt, t_now, who)


def poses(g, st: np.ndarray) -> list:
    """``[(x, y, heading)] x M``: every planned vehicle's pose at the state ``st [M,
    2]`` on its path in the game ``g``."""
    return [pose(*g.path_of(i), st[i, 0]) for i in range(len(st))]


class LoopParts:
    """What both loop bodies hold and do alike (:meth:`start` fills it): the game at the
    start ``g0``, the noisy-GT generator ``rng``, the ego's posterior about each opponent
    ``ests [M - 1]``, the latest plans, the replayed traffic as the planners see it
    (``seen``) and as it happens (``world``), the ``outcome``, the recorder ``rec`` and
    the number of ``steps``; their :meth:`record`, :meth:`observe` (and its
    ``observer``, if any) and :meth:`evidence`."""

    observer = None

    def start(self, agents, s_ip, cfg: PlannerConfig, sim, seed: int, traffic,
              timings) -> None:
        sizes = [(a.length, a.width) for a in agents]
        self.vmax = [a.vmax for a in agents]
        self.g0 = game_arrays(list(agents), cfg)
        self.rng = np.random.default_rng(seed)
        self.ests = [belief(sim.belief, sim.inference, a.gamma, sim.held_gamma)
                     for a in agents[1:]]
        self.plans = [None] * len(agents)
        self.seen = TrafficSeen(traffic)
        self.world = TrafficWorld(traffic, sizes, sim.sim_dt)
        self.steps = int(round(sim.duration_s / sim.sim_dt))
        self.outcome = Outcome(sizes, s_ip, [a.path.length for a in agents], self.steps,
                               [a.stop_s for a in agents])
        self.rec = Recorder(cfg.horizon, timings)

    def executed(self, st: np.ndarray, actions: list) -> list:
        """The accelerations ``[M]`` the agents execute at this step from their planned
        first actions ``actions [M]`` at the state ``st [M, 2]``; the others' as planned,
        the ego's through a jerk limit ``J = sim.jerk_limit`` (None: none):

        * moved from the acceleration it last achieved, ``a_eff = (v_k - v_{k-1}) /
          sim_dt`` (0 at rest or at its top speed), by at most ``J sim_dt``;
        * and within ``[-sqrt(2 J v), sqrt(2 J (v_max - v))]``: the most it can brake
          (accelerate) and still bring the acceleration to 0 at jerk ``J`` by the time it
          comes to rest (reaches its top speed), so that stopping is no step in the
          acceleration either (shedding ``a`` at ``J`` takes ``a / J`` s and ``a^2 /
          (2 J)`` m/s of speed).

        At the first step (no acceleration achieved yet) only the second holds. The plan
        does not know of the limit (it plans from the state, at any of its actions)."""
        limit, dt = self.sim.jerk_limit, self.sim.sim_dt
        if limit is None:
            return list(actions)
        speeds = self.rec.rec["v"]  # (this step's state is recorded before it decides)
        a, v_now = float(actions[0]), float(st[0, 1])
        if len(speeds) > 1:
            a_eff = (v_now - float(speeds[-2][0])) / dt
            a = min(max(a, a_eff - limit * dt), a_eff + limit * dt)
        room = max(0.0, self.vmax[0] - v_now)
        a = min(max(a, -np.sqrt(2 * limit * v_now)), np.sqrt(2 * limit * room))
        return [a] + list(actions[1:])

    def record(self, k: int, st: np.ndarray) -> bool:
        now = poses(self.g0, st)
        self.rec.state(k * self.sim.sim_dt, st, now, [e.estimate for e in self.ests])
        self.world.observe(k, now, st[:, 1])
        return self.outcome.observe(k, st, now)

    def observe(self, k: int, j: int, decision, v_then: float, v_now: float,
                action: float) -> float:
        span = self.sim.inference.window * self.sim.sim_dt
        weight = self.ests[j - 1].observe(decision, v_then, v_now, span,
                                          self.vmax[j], self.cfg.actions)
        if self.observer is not None:
            self.observer(k, decision, v_then, v_now, self.cfg.actions.index(action))
        return weight

    def evidence(self, weights: list) -> None:
        self.rec.evidence(weights)

    def after(self, k: int, st: np.ndarray) -> None:
        """After step ``k``'s move: a body whose agents follow a recording sets them
        here (the pair's replayed opponent); planned agents keep their states."""


class LoopBody(Protocol):
    def record(self, k: int, st: np.ndarray) -> bool:
        """Records step ``k``'s state ``[M, 2]``; whether the loop ends here."""

    def decide(self, k: int, st: np.ndarray) -> tuple[list, list]:
        """Every agent's acceleration ``[M]`` (m/s^2) and the ego's decision about each
        opponent ``[M - 1]`` at step ``k``."""

    def observe(self, k: int, j: int, decision, v_then: float, v_now: float,
                action: float) -> float:
        """The ego's update about opponent ``j`` from its ``decision`` ``window`` steps
        ago, its speed then and now and the acceleration it applied at step ``k``; the
        weight the observation got."""

    def evidence(self, weights: list) -> None:
        """The weights ``[M - 1]`` the step's observations got (0 before ``window``)."""

    def after(self, k: int, st: np.ndarray) -> None:
        """Sets, in place, the states ``st [M, 2]`` of agents that follow a recording,
        after step ``k``'s move."""


class Stepper:
    """:func:`run_steps` one step at a time, for a caller that acts between the steps
    (the Gymnasium environment sets the controlled car's action, then steps): the same
    code, so that a loop driven step by step is the loop :func:`run_steps` runs.
    :meth:`begin` records step 0, each :meth:`step` decides, moves and observes step
    ``k`` and records step ``k + 1``; each returns whether the loop has ended."""

    def __init__(self, body: LoopBody, st: np.ndarray, vmax, *, steps: int, dt: float,
                 window: int) -> None:
        self.body, self.st, self.vmax = body, st, vmax
        self.steps, self.dt, self.window = steps, dt, window
        self.decisions, self.speeds, self.k, self.done = [], [], 0, False
        self.actions: list = []

    def begin(self) -> bool:
        self.speeds.append(self.st[:, 1].copy())
        self.done = bool(self.body.record(0, self.st))
        return self.done

    def step(self) -> bool:
        if self.done:
            raise RuntimeError("the loop has ended: no step after its end")
        body, st, k, m = self.body, self.st, self.k, len(self.st)
        actions, decided = body.decide(k, st)
        self.decisions.append(decided)
        for i in range(m):
            st[i] = advance(st[i, 0], st[i, 1], actions[i], self.dt, self.vmax[i])
        body.after(k, st)
        self.actions = list(actions)
        if len(self.decisions) < self.window:
            body.evidence([0.0] * (m - 1))
        else:
            w = self.window
            body.evidence([body.observe(k, j, self.decisions[-w][j - 1],
                                        float(self.speeds[-w][j]), float(st[j, 1]),
                                        actions[j]) for j in range(1, m)])
        self.k = k + 1
        if self.k > self.steps:
            self.done = True
            return True
        self.speeds.append(st[:, 1].copy())
        self.done = bool(body.record(self.k, st))
        return self.done

    def run(self) -> None:
        """Every step to the loop's end."""
        if not self.begin():
            while not self.step():
                pass


def run_steps(body: LoopBody, st: np.ndarray, vmax, *, steps: int, dt: float,
              window: int) -> None:
    """Runs the loop from ``st [M, 2]`` (updated in place) for at most ``steps`` steps of
    ``dt`` s (``vmax [M]`` m/s; see the module docstring)."""
    Stepper(body, st, vmax, steps=steps, dt=dt, window=window).run()
