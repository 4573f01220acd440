"""The closed loop of M agents: every agent planned by PH-MCTS in the group's game every
simulation step, the ego (agent 0) inferring each opponent's gamma.

As in the pair's loop (:mod:`planner.loop.closed_loop`), with one game of M layers a step
(:mod:`planner.search.plan`):

* **Each agent's game.** All plan the same tree (right-of-way order). The ego plans with
  its true gamma and its current estimate of every opponent's; each opponent knows
  every gamma. Each agent's ranges lie on the layers of all the others (its heuristic's
  predictions of them). All execute their first planned acceleration for one step and
  plan again.
* **Heuristics** (:class:`GroupHeuristic`): ``noisy-gt`` — each other agent's latest
  plan re-simulated from its state with N(0, 0.4^2) m per point, K = 6 (constant speed
  before a plan exists); ``learned`` — a callback ``predict(who, record)`` (the
  composition root's ensemble on the simulated histories); ``none``.
* **Inference**, per opponent j (Algorithm 3, :class:`planner.inference.inference.
  GammaEstimator` each): every step the ego searches opponent j's view of the game (the
  gammas at the ego's estimates, ranges on everyone but j: the expectation of j's
  noisy-GT view, or the same learned predictions) and reads j's first-move values
  below the first actions of the agents before it (:func:`planner.search.extraction.
  action_stats`: j's reward ``gamma eg_j + (1 - gamma) o_j`` per action, ``o_j`` the
  others' mean egoism); the observed acceleration of j ``window`` steps later updates
  its posterior with the pair loop's likelihood and evidence weight (``o_j`` in the
  place of the ego's egoism).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from data.prediction import Prediction

from ..game.config import BELIEF_TOL, HEURISTICS, PlannerConfig
from ..game.dynamics import advance, pose
from ..game.game import Agent, game_arrays
from ..game.ranges import ranges_from_prediction
from ..search.extraction import action_stats, node_after
from ..search.plan import plan
from ..inference.inference import GammaEstimator
from .loop_traffic import LoopTraffic, TrafficSeen, TrafficWorld
from ..game.safety import boxes_overlap
from .sim_record import LoopStates, converged_at, traffic_fields


@dataclass(frozen=True)
class GroupHeuristic:
    kind: str = "none"
    predict: Callable | None = None

    def __post_init__(self) -> None:
        if self.kind not in HEURISTICS:
            raise ValueError(f"unknown heuristic {self.kind!r}")
        if (self.kind == "learned") != (self.predict is not None):
            raise ValueError("a predictor is needed for the learned heuristic, and only there")


@dataclass(frozen=True)
class GroupSimResult(LoopStates):
    """Per step ``t [n]``; ``s``, ``v``, ``a [n, M]``; ``xy [n, M, 2]``; ``heading [n, M]``;
    ``estimates [n, M - 1]`` (the ego's estimate of each opponent); ``gammas [M]`` (the
    truth); ``collision`` (any two planned cars), ``min_distance_m`` (over pairs),
    ``order`` (agent indices in the order they reached their interaction points; those
    that did not are left out), ``timing`` (ms per step: ``step_ms`` all plans and
    inference), ``traffic_outcome`` (:class:`planner.loop.loop_traffic.TrafficWorld`) and
    the replayed traffic (:class:`planner.loop.sim_record.TrafficRecord`)."""

    estimates: np.ndarray
    gammas: tuple
    collision: bool
    min_distance_m: float
    order: tuple
    timing: dict
    traffic_outcome: dict

    def converged_at_s(self, j: int, tol: float = BELIEF_TOL) -> float | None:
        """First time from which the estimate of opponent ``j`` (1-based agent index)
        stays within ``tol`` of the truth."""
        return converged_at(self.t, self.estimates[:, j - 1], self.gammas[j], tol)


def _plan_points(g, cfg, i, st, plan_actions):
    s, v = st[i]
    acts = plan_actions if plan_actions is not None else np.zeros(cfg.horizon)
    pts = []
    for a in acts:
        s, v = advance(s, v, a, cfg.dt, g.vmax[i])
        pts.append(pose(g.path[i], g.ds[i], s)[:2])
    return np.asarray(pts)


class _GroupLoop:
    def __init__(self, agents, cfg, sim, heuristic, seed, traffic) -> None:
        self.agents, self.cfg, self.sim, self.h = list(agents), cfg, sim, heuristic
        self.m, self.seed = len(agents), seed
        self.g0 = game_arrays(self.agents, cfg)
        self.rng = np.random.default_rng(seed)
        self.est = [GammaEstimator(sim.inference) for _ in range(self.m - 1)]
        self.plans = [None] * self.m
        self.seen = TrafficSeen(traffic)
        self.rec = {"t": [], "s": [], "v": [], "xy": [], "heading": []}

    def view(self, st, gammas):
        return [replace(a, s0=float(st[i, 0]), v0=float(st[i, 1]), gamma=float(g))
                for i, (a, g) in enumerate(zip(self.agents, gammas))]

    def prediction(self, j: int, st, t_now: float, expected: bool = False):
        h, cfg = self.h, self.cfg
        if h.kind == "none":
            return None
        if h.kind == "learned":
            return h.predict(j, self.rec)
        pts = _plan_points(self.g0, cfg, j, st, self.plans[j])
        if expected:  # the expectation of a noisy view: one mode, the noise's covariance
            covs = np.broadcast_to(np.eye(2) * self.sim.noise_m ** 2, (1, len(pts), 2, 2))
            return Prediction(pts[None], np.ones(1), covs.copy(), cfg.dt, t_now, j)
        return Prediction.from_ground_truth(pts, cfg.dt, t_now, j, self.rng, 6,
                                            self.sim.noise_m)

    def ranges(self, agents, preds, who):
        return [None if j == who or preds[j] is None else
                ranges_from_prediction(preds[j], agents[j], self.cfg, j)
                for j in range(self.m)]


def _step(loop: _GroupLoop, k: int, st: np.ndarray):
    """Every agent's plan and the ego's inference at step ``k``: ``(actions [M],
    decisions [M - 1], ms, the traffic ids within reach of the ego's plan)``."""
    cfg, sim = loop.cfg, loop.sim
    t_now = k * sim.sim_dt
    tr = {"obstacles": loop.seen.at(k), "t_root": t_now}
    t0 = time.perf_counter()
    truth = [a.gamma for a in loop.agents]
    ego_view = [truth[0]] + [e.estimate for e in loop.est]
    preds = [loop.prediction(j, st, t_now) for j in range(loop.m)]
    acts, near = [], ()
    for i in range(loop.m):
        agents = loop.view(st, ego_view if i == 0 else truth)
        res = plan(agents, cfg, "ph-mcts", loop.ranges(agents, preds, i), loop.h.kind,
                         sim.iterations, loop.seed * 1_000_003 + loop.m * k + i, **tr)
        loop.plans[i] = np.asarray(res.actions[i])
        acts.append(loop.plans[i][0])
        near = res.near_ids if i == 0 else near
    decisions = []
    expected = [loop.prediction(j, st, t_now, expected=True) if loop.h.kind == "noisy-gt"
                else preds[j] for j in range(loop.m)]
    for j in range(1, loop.m):
        agents = loop.view(st, ego_view)
        res = plan(agents, cfg, "ph-mcts", loop.ranges(agents, expected, j),
                         loop.h.kind, sim.inference.iterations or sim.iterations,
                         loop.seed * 1_000_003 + 500_000 + loop.m * k + j, keep_tree=True, **tr)
        first = [cfg.actions.index(res.actions[i][0]) for i in range(j)]
        # without split halves, as the group loop's inference was measured (tested)
        stats = action_stats(res.tree, node_after(res.tree, first), cfg.n_actions, j,
                             split=False)
        decisions.append(loop.est[j - 1].decision(stats))
    return acts, decisions, (time.perf_counter() - t0) * 1000, near


def _observe(loop: _GroupLoop, j: int, decision, v_then: float, v_now: float) -> None:
    span = loop.sim.inference.window * loop.sim.sim_dt
    loop.est[j - 1].observe(decision, v_then, v_now, span, loop.agents[j].vmax,
                            loop.cfg.actions)


def _poses(loop: _GroupLoop, st):
    return [pose(loop.g0.path[i], loop.g0.ds[i], st[i, 0]) for i in range(loop.m)]


def simulate_group(agents: list[Agent], s_ip, cfg: PlannerConfig, sim,
                   heuristic: GroupHeuristic | None = None, seed: int = 0,
                   traffic: LoopTraffic | None = None) -> GroupSimResult:
    """Runs the loop of ``agents`` (right-of-way order, true gammas; ``sim``: a
    :class:`planner.loop.SimConfig`); ``s_ip [M]``: each agent's arc length at
    its interaction point."""
    loop = _GroupLoop(agents, cfg, sim, heuristic or GroupHeuristic(), seed,
                      traffic or LoopTraffic())
    world = TrafficWorld(loop.seen.traffic, [(a.length, a.width) for a in agents], sim.sim_dt)
    st = loop.g0.state0.copy()
    steps = int(round(sim.duration_s / sim.sim_dt))
    rows = {"a": [], "est": [], "ms": [], "near": []}
    reached, collision, history = {}, False, []
    for k in range(steps + 1):
        poses = _poses(loop, st)
        for key, val in (("t", k * sim.sim_dt), ("s", st[:, 0].copy()), ("v", st[:, 1].copy()),
                         ("xy", [p[:2] for p in poses]), ("heading", [p[2] for p in poses])):
            loop.rec[key].append(val)
        rows["est"].append([e.estimate for e in loop.est])
        world.observe(k, poses, st[:, 1])
        for i in range(loop.m):
            if i not in reached and st[i, 0] >= s_ip[i]:
                reached[i] = k
            for j in range(i):
                collision |= boxes_overlap(*poses[i], agents[i].length / 2, agents[i].width / 2,
                                           *poses[j], agents[j].length / 2, agents[j].width / 2)
        if k == steps or any(st[i, 0] >= agents[i].path.length - 1 for i in range(loop.m)):
            break
        acts, decisions, ms, near = _step(loop, k, st)
        rows["near"].append(near)
        history.append(decisions)
        rows["a"].append(acts)
        rows["ms"].append(ms)
        for i in range(loop.m):
            st[i] = advance(st[i, 0], st[i, 1], acts[i], sim.sim_dt, agents[i].vmax)
        r = sim.inference.window
        if len(history) >= r:
            for j in range(1, loop.m):
                _observe(loop, j, history[-r][j - 1], loop.rec["v"][-r][j], st[j, 1])
    return _group_result(loop, rows, reached, collision, world)


def _group_result(loop: _GroupLoop, rows: dict, reached: dict, collision: bool,
                  world) -> GroupSimResult:
    """The loop's record as a :class:`GroupSimResult` (``reached``: agent -> the step it
    reached its interaction point)."""
    agents = loop.agents
    xy = np.asarray(loop.rec["xy"], float)
    n = len(xy)
    dist = min(float(np.hypot(*(xy[:, i] - xy[:, j]).T).min())
               for i in range(loop.m) for j in range(i))
    ms = np.asarray(rows["ms"])
    acts = rows["a"] + [[0.0] * loop.m] * (n - len(rows["a"]))
    return GroupSimResult(np.asarray(loop.rec["t"]), np.asarray(loop.rec["s"]),
                          np.asarray(loop.rec["v"]), np.asarray(acts, float), xy,
                          np.asarray(loop.rec["heading"]), np.asarray(rows["est"], float),
                          tuple(a.gamma for a in agents), bool(collision), dist,
                          tuple(sorted(reached, key=lambda i: (reached[i], i))),
                          {"step_ms": {"median": round(float(np.median(ms)), 3),
                                       "p99": round(float(np.percentile(ms, 99)), 3)}
                           if len(ms) else None}, world.summary(),
                          traffic_near=tuple(rows["near"]),
                          **{k: v for k, v in traffic_fields(world, n).items()
                             if k != "traffic_outcome"})
