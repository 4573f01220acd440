"""Closed-loop simulation: both agents planned by PH-MCTS every simulation step.

**Each agent's game.** Both plan the same Stackelberg game on their own reference paths:
the ego (the vehicle with right of way) is the leader, moving first in every step of the
tree, the opponent the follower — in the ego's tree and in the opponent's own tree.

* The ego plans with its true gamma and its *current estimate* of the opponent's gamma
  (:class:`~planner.inference.GammaEstimator`); its heuristic predicts the opponent
  (confidence ranges on the opponent's layers, the paper's case).
* The opponent plans knowing the ego's gamma and its own; its heuristic predicts the
  ego (ranges on the ego's layers).

Both execute the first planned acceleration for one step of ``sim_dt`` (0.1 s) and plan
again. **Inference** (:mod:`planner.inference.inference`): at every step
the ego reads the opponent's law of its first action from the opponent's game at the
same state (:mod:`planner.inference.sources`: by default one search at its estimate,
guided by the opponent's ranges on the ego: the same learned prediction the opponent
gets, or the expectation of its noisy view), and the next observed opponent acceleration
updates the posterior, weighted by how much it can tell the candidates apart.

**Heuristics**: :class:`~planner.loop.skeleton.LoopHeuristic`; the loop's step:
:func:`~planner.loop.skeleton.run_steps`.

**Joint prediction in the loop.** Every step records the opponent's positions at the
planning steps in the ego's joint plan (the *inferred* trajectory) and the most probable
mode of the ego's heuristic about the opponent (the *prediction*), see
:meth:`planner.loop.SimResult.joint_errors`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import NamedTuple, Protocol

import numpy as np

from data.constants import FRAME_DT
from data.prediction import Prediction

from ..game.config import DRIVERS, PRESETS, PlannerConfig
from ..game.game import Agent
from ..game.ranges import ranges_from_prediction
from ..inference.belief import BELIEFS
from ..inference.inference import InferenceConfig
from ..inference.law import OpponentLaw, law_features
from ..inference.probing import probe, probe_block
from ..inference.sources import OpponentGame, law_source
from ..search.plan import plan
from .idm import IdmOpponent, opponent_action
from .loop_traffic import LoopTraffic
from .sim_record import TIMINGS, Recorder, SimResult, loop_joint
from .skeleton import LoopHeuristic, LoopParts, Stepper, plan_view, poses

__all__ = ["PRESETS", "DRIVERS", "SimConfig", "Replay", "IdmOpponent", "LoopHeuristic",
           "Observer", "StateHook", "GameState", "LoopTraffic", "SimResult", "loop_joint",
           "simulate", "start_loop"]


@dataclass(frozen=True)
class SimConfig:
    duration_s: float = 8.0
    sim_dt: float = FRAME_DT  # one recorded frame
    iterations: int = 30000
    noise_m: float = 0.4
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    belief: str = "infer"
    held_gamma: float | None = None
    opponent_driver: str = "ph-mcts"
    jerk_limit: float | None = None

    def __post_init__(self) -> None:
        """``belief`` (:data:`planner.inference.BELIEFS`): what the ego believes of each
        opponent's gamma; ``held_gamma``: the ``fixed`` belief's value (None: the
        prior's mean), only with ``fixed``; ``opponent_driver`` (:data:`DRIVERS`): who
        drives the opponent, PH-MCTS at its gamma or the recorded human (``log``, see
        :class:`Replay`); ``jerk_limit`` (m/s^3, None: none): the ego's executor,
        :meth:`planner.loop.skeleton.LoopParts.executed`."""
        if not (self.duration_s > 0 and 0 < self.sim_dt <= 0.5 and self.iterations >= 1):
            raise ValueError("duration_s > 0, 0 < sim_dt <= 0.5 and iterations >= 1 required")
        if self.jerk_limit is not None and not 0 < self.jerk_limit < math.inf:
            raise ValueError("jerk_limit must be a finite m/s^3 > 0 (None: none)")
        if self.belief not in BELIEFS:
            raise ValueError(f"belief must be one of {', '.join(BELIEFS)}")
        if self.held_gamma is not None and not (self.belief == "fixed"
                                                and 0 <= self.held_gamma <= 1):
            raise ValueError("held_gamma is the fixed belief's value, in [0, 1]")
        if self.opponent_driver not in DRIVERS:
            raise ValueError(f"opponent_driver must be one of {', '.join(DRIVERS)}")
        if self.opponent_driver != "ph-mcts" and self.belief == "oracle":
            raise ValueError(f"no oracle for the {self.opponent_driver} driver: its gamma "
                             "has no truth")


@dataclass(frozen=True)
class Replay:
    """The recorded opponent (``opponent_driver="log"``, nuPlan's non-reactive agent):
    its arc length ``s [n]`` (m) and speed ``v [n]`` (m/s) along its path at every
    ``sim_dt`` from the start (``n >= 2``). The loop sets the opponent to these states
    step by step and ends with them; its action at step k is the recorded mean
    acceleration ``(v[k + 1] - v[k]) / sim_dt``, which the ego observes as it observes a
    planned opponent's."""

    s: np.ndarray
    v: np.ndarray

    def __post_init__(self) -> None:
        s, v = np.asarray(self.s, float), np.asarray(self.v, float)
        if s.ndim != 1 or s.shape != v.shape or len(s) < 2 or not np.all(np.isfinite(s)) \
                or not np.all(np.isfinite(v)):
            raise ValueError("a replay needs finite s [n] and v [n], n >= 2")
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "v", np.maximum(v, 0.0))

    @property
    def steps(self) -> int:
        return len(self.s) - 1

    def action(self, k: int, dt: float) -> float:
        return float((self.v[k + 1] - self.v[k]) / dt)


class Predictor(Protocol):
    def __call__(self, who: int, record: dict) -> Prediction:
        """The prediction of agent ``who`` (0 ego, 1 opponent) from the loop's record so
        far (lists ``t``, ``s``, ``v``, ``xy``, ``heading`` per step)."""


class Observer(Protocol):
    def __call__(self, k: int, decision, v_then: float, v_now: float, action: int) -> None:
        """Called after each inference update, at step ``k``: the ``decision`` it read
        (a search's ``(R [M, A], se [M, A], lambda)`` or a
        :class:`planner.inference.LawDecision`), the opponent's speed at the decision and
        now, and the index of the action the opponent took."""


class GameState(NamedTuple):
    """The opponent's game at step ``k`` as the loop played it: the ego ``ego`` and the
    opponent ``opponent`` (its true gamma) at their states, the confidence ranges on the
    ego that guide the inference (the opponent's own with the learned heuristic), the
    traffic the searches check at ``t_root``, the law's features ``x [F]``
    (:func:`planner.inference.law_features`, and the probe's
    :func:`planner.inference.probe_block` after them where the law has a probe), the index
    of the action the opponent took and the ego's posterior over its candidates ``weights
    [M]`` before this step's observation."""

    k: int
    ego: Agent
    opponent: Agent
    ranges: object
    obstacles: list
    t_root: float
    features: np.ndarray
    action: int
    weights: np.ndarray


class StateHook(Protocol):
    def __call__(self, state: GameState) -> None:
        """Called at every step with the opponent's game (``phmcts train-law`` labels
        the states a loop visits with more searches of it)."""


@dataclass
class _Loop(LoopParts):
    """The pair's loop body (:class:`planner.loop.skeleton.LoopBody`): the state it
    carries between steps (:class:`planner.loop.skeleton.LoopParts`) and its step."""

    ego: Agent
    opponent: Agent
    cfg: PlannerConfig
    sim: SimConfig
    heuristic: LoopHeuristic
    seed: int
    s_ip: tuple
    source: object
    traffic: LoopTraffic
    law: OpponentLaw | None = None
    on_state: StateHook | None = None
    observer: Observer | None = None
    replay: Replay | None = None
    idm: IdmOpponent | None = None
    ego_policy: object = None  # (k, st) -> the ego's acceleration; None: PH-MCTS plans
    opponent_policy: object = None  # the same for the opponent (both driven from outside)

    def __post_init__(self) -> None:
        self.start((self.ego, self.opponent), self.s_ip, self.cfg, self.sim, self.seed,
                   self.traffic, TIMINGS)
        self.est = self.ests[0]
        if self.replay is not None:  # the loop ends with the recording
            self.steps = self.outcome.steps = min(self.steps, self.replay.steps)
            self.outcome.judged[1] = False  # a recorded human's stops are the recording's

    def after(self, k: int, st: np.ndarray) -> None:
        """The recorded opponent's state after step ``k`` (a planned one's stays)."""
        if self.replay is not None:
            st[1] = self.replay.s[k + 1], self.replay.v[k + 1]

    def agents(self, st: np.ndarray, gamma_o: float) -> tuple[Agent, Agent]:
        e, o, owed = self.ego, self.opponent, self.outcome.owed
        return (replace(e, s0=float(st[0, 0]), v0=float(st[0, 1]), stop_s=owed[0]),
                replace(o, s0=float(st[1, 0]), v0=float(st[1, 1]), gamma=float(gamma_o),
                        stop_s=owed[1]))

    def prediction(self, about: int, st, t_now: float) -> Prediction | None:
        """The heuristic's prediction of agent ``about`` (0 ego, 1 opponent), or None."""
        h = self.heuristic
        if h.kind == "noisy-gt":
            return plan_view(self.g0, self.cfg, about, st, self.plans[about], t_now,
                             self.sim.noise_m, self.rng)
        return h.predict(about, self.rec.rec) if h.kind == "learned" else None

    def step_seed(self, k: int, who: int) -> int:
        return self.seed * 1_000_003 + 2 * k + who

    def decide(self, k: int, st: np.ndarray) -> tuple[list, list]:
        step = _decide if self.ego_policy is None else _decide_external
        acts, decision, inferred, predicted, ms, near = step(self, k, st)
        acts = self.executed(st, acts)
        self.rec.decision(acts, inferred, predicted, ms, near)
        return acts, [decision]


def _ranges(pred, agent: Agent, cfg: PlannerConfig, about: int):
    return None if pred is None else ranges_from_prediction(pred, agent, cfg, agent=about)


def _decide(loop: _Loop, k: int, st: np.ndarray):
    """Both agents' step and the ego's inference at step ``k``: ``(actions [2],
    decision, inferred [N, 2], predicted [N, 2] or None, ms, near)`` (``near``: the
    traffic vehicles within reach of the ego's plan)."""
    cfg, sim, est = loop.cfg, loop.sim, loop.est
    t_now = k * sim.sim_dt
    ms = {}
    tr = {"obstacles": loop.seen.at(k), "t_root": t_now}
    # the ego: its prediction of the opponent, its plan with the estimate
    t0 = time.perf_counter()
    e, o = loop.agents(st, est.estimate)
    pred_o = loop.prediction(1, st, t_now)
    ego_plan = plan([e, o], cfg, "ph-mcts", _ranges(pred_o, o, cfg, 1), "heuristic",
                    sim.iterations, loop.step_seed(k, 0), **tr)
    loop.plans[0] = np.asarray(ego_plan.ego_actions)
    ego_ms = (time.perf_counter() - t0) * 1000
    t0 = time.perf_counter()
    e, o, pred_e_ms, ranges_e, opp_first = _opponent_step(loop, k, st, tr)
    ms["opponent_step_ms"] = (time.perf_counter() - t0) * 1000
    # the ego's inference (none where it holds the truth or one gamma)
    decision, ms["inference_ms"] = None, 0.0
    if sim.belief == "infer":
        if loop.heuristic.kind == "learned":  # the ego would compute the same prediction
            ego_ms += pred_e_ms  # (deterministic: computed once and timed for both)
        t0 = time.perf_counter()
        decision, x, ranges_e = _infer(loop, k, st, (e, o), ranges_e, tr)
        ms["inference_ms"] = (time.perf_counter() - t0) * 1000
        if loop.on_state is not None:
            loop.on_state(GameState(k, e, o, ranges_e, tr["obstacles"], t_now, x,
                                    cfg.actions.index(loop.plans[1][0]), est.weights.copy()))
    ms["ego_step_ms"] = ego_ms + ms["inference_ms"]
    predicted = None if pred_o is None else pred_o.resample(cfg.dt, cfg.horizon).most_likely()
    first = loop.plans[1][0] if opp_first is None else opp_first
    return ((loop.plans[0][0], first), decision, ego_plan.opponent_xy[1:],
            predicted, ms, ego_plan.near_ids)


def _decide_external(loop: _Loop, k: int, st: np.ndarray):
    """:func:`_decide` where the ego's action comes from outside (``loop.ego_policy``:
    a user's policy in the environment): no plan and no inference of the ego's; the
    opponent's step as ever."""
    t_now = k * loop.sim.sim_dt
    ms = {"inference_ms": 0.0}
    tr = {"obstacles": loop.seen.at(k), "t_root": t_now}
    t0 = time.perf_counter()
    a_ego = float(loop.ego_policy(k, st))
    ms["ego_step_ms"] = (time.perf_counter() - t0) * 1000
    t0 = time.perf_counter()
    _, _, _, _, opp_first = _opponent_step(loop, k, st, tr)
    ms["opponent_step_ms"] = (time.perf_counter() - t0) * 1000
    first = loop.plans[1][0] if opp_first is None else opp_first
    return (a_ego, first), None, np.full((loop.cfg.horizon, 2), np.nan), None, ms, ()


def _infer(loop: _Loop, k: int, st: np.ndarray, agents, ranges_e, tr: dict):
    """The ego's decision about the opponent at step ``k`` from the opponent's game (the
    ego and opponent ``agents``), guided by the opponent's ranges on the ego ``ranges_e``
    (with noisy GT, the expectation of its view instead): ``(decision, the law's input
    or None, the ranges used)``."""
    cfg, sim = loop.cfg, loop.sim
    e, o = agents
    if loop.heuristic.kind == "noisy-gt":  # the expectation of the opponent's view
        ranges_e = _ranges(plan_view(loop.g0, cfg, 0, st, loop.plans[0], tr["t_root"],
                                     sim.noise_m), e, cfg, 0)
    x = _law_input(loop, k, e, o, ranges_e, tr)
    game = OpponentGame(e, o, cfg, ranges_e, tr["obstacles"], tr["t_root"],
                        loop.seed * 1_000_003 + 500_000 + k, x)
    return loop.source.decide(game, loop.est), x, ranges_e


def _opponent_step(loop: _Loop, k: int, st: np.ndarray, tr: dict):
    """The opponent's step: its prediction of the ego (``ranges_e``, which the ego's
    inference reuses; ``pred_ms`` its time; made only where its plan or that inference
    reads it) and its plan with its true gamma
    (``loop.plans[1]``), or, replayed, its recorded acceleration (``first``):
    ``(ego, opponent, pred_ms, ranges_e, first or None)``."""
    cfg, sim = loop.cfg, loop.sim
    e, o = loop.agents(st, loop.opponent.gamma)
    plans = loop.replay is None and loop.idm is None and loop.opponent_policy is None
    infers = loop.ego_policy is None and sim.belief == "infer"
    t1 = time.perf_counter()
    pred_e = loop.prediction(0, st, tr["t_root"]) if plans or infers else None
    pred_ms = (time.perf_counter() - t1) * 1000
    ranges_e = _ranges(pred_e, e, cfg, 0)
    if loop.replay is not None:  # the recorded human: no plan, its recorded acceleration
        return e, o, pred_ms, ranges_e, loop.replay.action(k, sim.sim_dt)
    if loop.idm is not None:  # IDM: no plan, its rule's acceleration
        return e, o, pred_ms, ranges_e, opponent_action(loop, k, st)
    if loop.opponent_policy is not None:  # driven from outside
        return e, o, pred_ms, ranges_e, float(loop.opponent_policy(k, st))
    opp_plan = plan([e, o], cfg, "ph-mcts", ranges_e, "heuristic", sim.iterations,
                    loop.step_seed(k, 1), **tr)
    loop.plans[1] = np.asarray(opp_plan.opponent_actions)
    return e, o, pred_ms, ranges_e, None


def _law_input(loop: _Loop, k: int, e: Agent, o: Agent, ranges_e, tr: dict):
    """The learned law's input at step ``k`` (the opponent's game as features, and the
    probe search's block where the law reads one), or None where no law or state hook
    needs it."""
    if loop.law is None and loop.on_state is None:
        return None
    x = law_features(e, o, loop.s_ip, ranges_e, tr["obstacles"], tr["t_root"], loop.cfg,
                     paths=(loop.g0.path_of(1), loop.g0.path_of(0)))
    probe_n = int(getattr(loop.law, "probe_iterations", 0) or 0)
    if probe_n:  # the law reads a small search of the opponent's game too
        x = np.concatenate([x, probe_block(probe(
            e, o, loop.cfg, ranges_e, probe_n, loop.seed * 1_000_003 + 700_000 + k, **tr))])
    return x


def _warm_up(loop: _Loop, st: np.ndarray) -> None:
    """One untimed, throw-away search and prediction before the loop, so that the step
    timings measure steps, not numba's loading of its compiled kernels or the
    predictor's first call (a real-time system does this at start-up)."""
    e, o = loop.agents(st, loop.opponent.gamma)
    plan([e, o], loop.cfg, "ph-mcts", None, "none", 50, 0)
    if loop.heuristic.kind == "learned":
        probe_rec = Recorder(loop.cfg.horizon)
        probe_rec.state(0.0, st, poses(loop.g0, st), [loop.est.estimate])
        loop.heuristic.predict(1, probe_rec.rec)


def simulate(ego: Agent, opponent: Agent, s_ip: tuple[float, float], cfg: PlannerConfig,
             sim: SimConfig, heuristic: LoopHeuristic | None = None, seed: int = 0,
             traffic: LoopTraffic | None = None, *, observer: Observer | None = None,
             law: OpponentLaw | None = None, on_state: StateHook | None = None,
             replay: Replay | None = None, idm: IdmOpponent | None = None) -> SimResult:
    """Runs the closed loop from the agents' states; ``ego.gamma``/``opponent.gamma`` are
    the true gammas; ``traffic``: the replayed vehicles and the planners' view of them
    (:mod:`planner.loop.loop_traffic`; none by default); ``observer``: sees every inference
    update (for studies of the inference, e.g. ``experiment opponent-model``); ``law``:
    the learned law of the opponent's first action, required with
    ``sim.inference.law == "learned"`` and only there (:mod:`planner.inference.law`);
    ``on_state``: sees the opponent's game at every step (:class:`GameState`);
    ``replay``: the recorded opponent, required with ``sim.opponent_driver == "log"``
    and only there (with the learned heuristic or none: a noisy view of a plan needs a
    plan; no state hook); ``idm``: the IDM opponent, required with
    ``sim.opponent_driver == "idm"`` and only there (likewise)."""
    loop, st = start_loop(ego, opponent, s_ip, cfg, sim, heuristic, seed, traffic,
                          observer=observer, law=law, on_state=on_state, replay=replay,
                          idm=idm)
    stepper(loop, st).run()
    return result_of(loop)


def start_loop(ego: Agent, opponent: Agent, s_ip: tuple[float, float], cfg: PlannerConfig,
               sim: SimConfig, heuristic: LoopHeuristic | None = None, seed: int = 0,
               traffic: LoopTraffic | None = None, *, observer: Observer | None = None,
               law: OpponentLaw | None = None, on_state: StateHook | None = None,
               replay: Replay | None = None, idm: IdmOpponent | None = None,
               ego_policy=None, opponent_policy=None) -> tuple["_Loop", np.ndarray]:
    """:func:`simulate`'s loop before its first step: ``(body, st [2, 2])`` to run whole
    or step by step with :func:`stepper`; ``ego_policy(k, st) -> acceleration``: the ego driven from outside
    (no plan, no inference of its own); ``opponent_policy`` likewise for the opponent
    (PettingZoo's parallel environment drives both; the opponent driver stays
    ``ph-mcts`` in name, no plan is made)."""
    heuristic = heuristic or LoopHeuristic()
    for name, what, given in (("log", "a replay", replay), ("idm", "an IdmOpponent", idm)):
        if (given is not None) != (sim.opponent_driver == name):
            raise ValueError(f"{what} is the {name} driver's, and the {name} driver "
                             "needs one")
    if (replay is not None or idm is not None) and (heuristic.kind == "noisy-gt"
                                                    or on_state is not None):
        raise ValueError("an opponent who does not plan has no plan to view noisily or "
                         "to label")
    loop = _Loop(ego, opponent, cfg, sim, heuristic, seed, tuple(s_ip),
                 law_source(sim.inference, sim.iterations, law), traffic or LoopTraffic(),
                 law=law, on_state=on_state, observer=observer, replay=replay, idm=idm,
                 ego_policy=ego_policy, opponent_policy=opponent_policy)
    st = loop.g0.state0.copy()  # [2, 2]: (s, v) of the ego and the opponent
    _warm_up(loop, st)
    return loop, st


def stepper(loop: "_Loop", st: np.ndarray) -> Stepper:
    """The loop of :func:`start_loop` as a :class:`planner.loop.skeleton.Stepper`."""
    return Stepper(loop, st, loop.vmax, steps=loop.steps, dt=loop.sim.sim_dt,
                   window=loop.sim.inference.window)


def result_of(loop: "_Loop") -> SimResult:
    """The :class:`SimResult` of a loop so far (all of it once it has ended)."""
    return loop.rec.result((loop.ego.gamma, loop.opponent.gamma), loop.outcome, loop.world)
