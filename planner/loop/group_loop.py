"""The closed loop of M agents: every agent planned by PH-MCTS in the group's game every
simulation step, the ego (agent 0) inferring each opponent's gamma.

As in the pair's loop (:mod:`planner.loop.closed_loop`), with one game of M layers a step
(:mod:`planner.search.plan`):

* **Each agent's game.** All plan the same tree (right-of-way order). The ego plans with
  its true gamma and its current estimate of every opponent's; each opponent knows
  every gamma. Each agent's ranges lie on the layers of all the others (its heuristic's
  predictions of them). All execute their first planned acceleration for one step and
  plan again.
* **Heuristics**: the pair's (:class:`planner.loop.skeleton.LoopHeuristic`), about
  every other agent; the step: :func:`planner.loop.skeleton.run_steps`; the result: the
  pair's :class:`planner.loop.SimResult` with M agents.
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
from dataclasses import replace

import numpy as np

from ..game.config import PlannerConfig
from ..game.game import Agent
from ..game.ranges import ranges_from_prediction
from ..search.extraction import action_stats, node_after
from ..search.plan import plan
from .loop_traffic import LoopTraffic
from .sim_record import SimResult
from .skeleton import LoopHeuristic, LoopParts, Stepper, plan_view, run_steps


class _GroupLoop(LoopParts):
    """The group's loop body (:class:`planner.loop.skeleton.LoopBody`; its state:
    :class:`planner.loop.skeleton.LoopParts`)."""

    def __init__(self, agents, s_ip, cfg, sim, heuristic, seed, traffic, driven=None) -> None:
        self.agents, self.cfg, self.sim, self.h = list(agents), cfg, sim, heuristic
        self.m, self.seed, self.driven = len(agents), seed, driven
        self.start(self.agents, s_ip, cfg, sim, seed, traffic, ("step_ms",))

    def view(self, st, gammas):
        owed = self.outcome.owed
        return [replace(a, s0=float(st[i, 0]), v0=float(st[i, 1]), gamma=float(g),
                        stop_s=owed[i]) for i, (a, g) in enumerate(zip(self.agents, gammas))]

    def prediction(self, j: int, st, t_now: float, expected: bool = False):
        """The heuristic's prediction of agent ``j`` (with ``expected``, the expectation
        of its noisy-GT view), or None."""
        if self.h.kind == "none":
            return None
        if self.h.kind == "learned":
            return self.h.predict(j, self.rec.rec)
        return plan_view(self.g0, self.cfg, j, st, self.plans[j], t_now, self.sim.noise_m,
                         None if expected else self.rng)

    def ranges(self, agents, preds, who):
        return [None if j == who or preds[j] is None else
                ranges_from_prediction(preds[j], agents[j], self.cfg, j)
                for j in range(self.m)]

    def decide(self, k: int, st: np.ndarray) -> tuple[list, list]:
        t0 = time.perf_counter()
        if self.driven is not None:  # every agent driven from outside: no plan, no belief
            acts = [float(a) for a in self.driven(k, st)]
            self.rec.decision(acts, self.rec.none, None,
                              {"step_ms": (time.perf_counter() - t0) * 1000})
            return acts, [None] * (self.m - 1)
        preds = [self.prediction(j, st, k * self.sim.sim_dt) for j in range(self.m)]
        acts, inferred, predicted, near = _plans(self, k, st, preds)
        decisions = (_inference(self, k, st, preds) if self.sim.belief == "infer"
                     else [None] * (self.m - 1))  # the truth or a held gamma: no search
        acts = self.executed(st, acts)
        self.rec.decision(acts, inferred, predicted,
                          {"step_ms": (time.perf_counter() - t0) * 1000}, near)
        return acts, decisions


def _plans(loop: _GroupLoop, k: int, st: np.ndarray, preds: list):
    """Every agent's plan at step ``k`` from the heuristic's predictions ``preds [M]``:
    ``(actions [M], the ego's plan of agent 1 [N, 2], the ego's most probable
    prediction of it [N, 2] or None, the traffic ids within reach of the ego's
    plan)``."""
    cfg, sim = loop.cfg, loop.sim
    tr = {"obstacles": loop.seen.at(k), "t_root": k * sim.sim_dt}
    truth = [a.gamma for a in loop.agents]
    ego_view = [truth[0]] + [e.estimate for e in loop.ests]
    acts = []
    for i in range(loop.m):
        agents = loop.view(st, ego_view if i == 0 else truth)
        res = plan(agents, cfg, "ph-mcts", loop.ranges(agents, preds, i), loop.h.kind,
                   sim.iterations, loop.seed * 1_000_003 + loop.m * k + i, **tr)
        loop.plans[i] = np.asarray(res.actions[i])
        acts.append(loop.plans[i][0])
        if i == 0:
            inferred, near = res.xy[1][1:], res.near_ids
    predicted = None if preds[1] is None else \
        preds[1].resample(cfg.dt, cfg.horizon).most_likely()
    return acts, inferred, predicted, near


def _inference(loop: _GroupLoop, k: int, st: np.ndarray, preds: list) -> list:
    """The ego's decision about each opponent ``j`` at step ``k`` ``[M - 1]``: a search
    of j's view of the game (the ranges on everyone else: the step's predictions
    ``preds``, or with noisy GT the expectation of j's view), read below the first
    actions of the agents before it."""
    cfg, sim = loop.cfg, loop.sim
    t_now = k * sim.sim_dt
    tr = {"obstacles": loop.seen.at(k), "t_root": t_now}
    ego_view = [loop.agents[0].gamma] + [e.estimate for e in loop.ests]
    expected = [loop.prediction(j, st, t_now, expected=True) for j in range(loop.m)] \
        if loop.h.kind == "noisy-gt" else preds
    decisions = []
    for j in range(1, loop.m):
        agents = loop.view(st, ego_view)
        res = plan(agents, cfg, "ph-mcts", loop.ranges(agents, expected, j), loop.h.kind,
                   sim.iterations, loop.seed * 1_000_003 + 500_000 + loop.m * k + j,
                   keep_tree=True, **tr)
        first = [cfg.actions.index(res.actions[i][0]) for i in range(j)]
        # without split halves, as the group loop's inference was measured (tested)
        stats = action_stats(res.tree, node_after(res.tree, first), cfg.n_actions, j,
                             split=False)
        decisions.append(loop.ests[j - 1].decision(stats))
    return decisions


def start_group(agents: list[Agent], s_ip, cfg: PlannerConfig, sim, seed: int = 0,
                traffic: LoopTraffic | None = None, *, driven) -> tuple[_GroupLoop, Stepper]:
    """The group's loop with every agent driven from outside, ``driven(k, st) -> [M]``
    accelerations (m/s^2; the PettingZoo group of three), and its :class:`Stepper` (not
    begun): the same body, recording, outcome and traffic as :func:`simulate_group`,
    without planning or inference. Its result: ``loop.rec.result(gammas, loop.outcome,
    loop.world)``."""
    loop = _GroupLoop(agents, s_ip, cfg, replace(sim, belief="fixed"), LoopHeuristic(),
                      seed, traffic or LoopTraffic(), driven)
    st = loop.g0.state0.copy()
    return loop, Stepper(loop, st, loop.vmax, steps=loop.steps, dt=sim.sim_dt,
                         window=sim.inference.window)


def simulate_group(agents: list[Agent], s_ip, cfg: PlannerConfig, sim,
                   heuristic: LoopHeuristic | None = None, seed: int = 0,
                   traffic: LoopTraffic | None = None) -> SimResult:
    """Runs the loop of ``agents`` (right-of-way order, true gammas; ``sim``: a
    :class:`planner.loop.SimConfig`); ``s_ip [M]``: each agent's arc length at
    its interaction point."""
    loop = _GroupLoop(agents, s_ip, cfg, sim, heuristic or LoopHeuristic(), seed,
                      traffic or LoopTraffic())
    st = loop.g0.state0.copy()
    run_steps(loop, st, loop.vmax, steps=loop.steps, dt=sim.sim_dt,
              window=sim.inference.window)
    return loop.rec.result(tuple(a.gamma for a in agents), loop.outcome, loop.world)
