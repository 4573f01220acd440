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
again. **Inference** (:func:`inference_values`, :mod:`planner.inference.inference`): at every step
the ego also searches the opponent's game from the same state (the opponent's ranges on
the ego: the same learned prediction the opponent gets, or the ego's own fresh noisy
draw of its plan), and the next observed opponent acceleration updates the posterior,
weighted by how much it can tell the candidates apart.

**Heuristics** (:class:`LoopHeuristic`, one vocabulary with the CLI: ``learned |
noisy-gt | none``): ``learned`` calls a :class:`Predictor` ``predict(who, record) ->
Prediction`` (the composition root passes the learned predictor run on the simulated
histories); ``noisy-gt`` is the closed-loop analogue of the paper's noisy ground truth:
the other agent's latest plan re-simulated from its current state, N(0, 0.4^2) m per
point, K = 6 (before any plan exists, constant velocity); ``none`` plans without one.

**Joint prediction in the loop.** Every step records the opponent's positions at the
planning steps in the ego's joint plan (the *inferred* trajectory) and the most probable
mode of the ego's heuristic about the opponent (the *prediction*), see
:meth:`planner.loop.SimResult.joint_errors`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import NamedTuple, Protocol

import numpy as np

from data.constants import FRAME_DT
from data.prediction import Prediction

from ..game.config import HEURISTICS, PRESETS, PlannerConfig
from ..game.dynamics import advance, pose
from ..game.game import Agent, game_arrays
from ..game.ranges import ranges_from_prediction
from ..inference.inference import GammaEstimator, InferenceConfig, evidence
from ..inference.law import OpponentLaw, first_move, law_decision, law_features
from ..inference.probing import probe, probe_block
from .loop_traffic import LoopTraffic, TrafficSeen, TrafficWorld
from ..search.plan import plan
from .sim_record import Outcome, Recorder, SimResult, loop_joint

__all__ = ["PRESETS", "SimConfig", "LoopHeuristic", "Observer", "StateHook", "GameState",
           "LoopTraffic", "SimResult", "loop_joint", "simulate", "inference_values"]


@dataclass(frozen=True)
class SimConfig:
    duration_s: float = 8.0
    sim_dt: float = FRAME_DT  # one recorded frame
    iterations: int = 30000
    noise_m: float = 0.4
    inference: InferenceConfig = field(default_factory=InferenceConfig)

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and 0 < self.sim_dt <= 0.5 and self.iterations >= 1):
            raise ValueError("duration_s > 0, 0 < sim_dt <= 0.5 and iterations >= 1 required")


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


@dataclass(frozen=True)
class LoopHeuristic:
    """Which heuristic both planners use (``kind`` in ``learned | noisy-gt | none``);
    ``predict`` is required for ``learned`` and only there."""

    kind: str = "none"
    predict: Predictor | None = None

    def __post_init__(self) -> None:
        if self.kind not in HEURISTICS:
            raise ValueError(f"unknown heuristic {self.kind!r} (choose from "
                            f"{', '.join(HEURISTICS)})")
        if (self.kind == "learned") != (self.predict is not None):
            raise ValueError("a predictor is needed for the learned heuristic, and only there")


def _plan_points(g, cfg: PlannerConfig, who: int, st: np.ndarray, plan_actions):
    """``[N, 2]``: agent ``who``'s latest plan re-simulated from its state ``st [4]``
    (constant speed before any plan exists)."""
    s, v = st[2 * who], st[2 * who + 1]
    path, ds = g.path_of(who)
    acts = plan_actions if plan_actions is not None else np.zeros(cfg.horizon)
    pts = []
    for a in acts:
        s, v = advance(s, v, a, cfg.dt, g.vmax[who])
        pts.append(pose(path, ds, s)[:2])
    return np.asarray(pts)


def _noisy_plan(g, cfg: PlannerConfig, who: int, st: np.ndarray, plan_actions, rng,
                noise_m: float, t_now: float) -> Prediction:
    return Prediction.from_ground_truth(_plan_points(g, cfg, who, st, plan_actions), cfg.dt,
                                        t_now, who, rng, 6, noise_m)


def _expected_noisy_plan(g, cfg: PlannerConfig, who: int, st: np.ndarray, plan_actions,
                         noise_m: float, t_now: float) -> Prediction:
    """What the ego can know of the opponent's noisy-GT view of it: the view's
    expectation, one mode on its own plan with the noise's covariance. (A fresh noisy
    draw of its own, as before, differs from the opponent's draw by twice the noise's
    variance, the expectation by once.)"""
    pts = _plan_points(g, cfg, who, st, plan_actions)
    covs = np.broadcast_to(np.eye(2) * noise_m ** 2, (1, len(pts), 2, 2)).copy()
    return Prediction(pts[None], np.ones(1), covs, cfg.dt, t_now, who)


@dataclass
class _Loop:
    """The state one loop carries between steps."""

    ego: Agent
    opponent: Agent
    cfg: PlannerConfig
    sim: SimConfig
    heuristic: LoopHeuristic
    seed: int
    g0: object = None
    rng: np.random.Generator = None
    est: GammaEstimator = None
    plans: dict = field(default_factory=lambda: {0: None, 1: None})
    seen: TrafficSeen = None
    s_ip: tuple = (0.0, 0.0)
    law: OpponentLaw | None = None
    on_state: StateHook | None = None

    def __post_init__(self) -> None:
        self.g0 = game_arrays([self.ego, self.opponent], self.cfg)
        self.rng = np.random.default_rng(self.seed)
        self.est = GammaEstimator(self.sim.inference)

    def agents(self, st: np.ndarray, gamma_o: float) -> tuple[Agent, Agent]:
        e, o = self.ego, self.opponent
        return (replace(e, s0=float(st[0]), v0=float(st[1])),
                replace(o, s0=float(st[2]), v0=float(st[3]), gamma=float(gamma_o)))

    def prediction(self, about: int, st, t_now: float, record) -> Prediction | None:
        """The heuristic's prediction of agent ``about`` (0 ego, 1 opponent), or None."""
        h = self.heuristic
        if h.kind == "noisy-gt":
            return _noisy_plan(self.g0, self.cfg, about, st, self.plans[about], self.rng,
                               self.sim.noise_m, t_now)
        return h.predict(about, record) if h.kind == "learned" else None

    def step_seed(self, k: int, who: int) -> int:
        return self.seed * 1_000_003 + 2 * k + who


def _poses(g, st: np.ndarray) -> list:
    """``[(x, y, heading)] x 2``: both vehicles' poses at the state ``st [4]``."""
    return [pose(*g.path_of(0), st[0]), pose(*g.path_of(1), st[2])]


def _ranges(pred, agent: Agent, cfg: PlannerConfig, about: int):
    return None if pred is None else ranges_from_prediction(pred, agent, cfg, agent=about)


def inference_values(e: Agent, o: Agent, cfg: PlannerConfig, ranges, est: GammaEstimator,
                     iterations: int, seed: int, *, obstacles=None, t_root: float = 0.0):
    """``(R [M, A], se [M, A], lambda)``: every candidate's value of each first action of
    the opponent in its own game from the current state (NaN: unsafe, untried or pruned)
    with standard errors, and the evidence weight (:mod:`planner.inference.inference`). With
    ``searches="estimate"`` one search at the current estimate serves all candidates;
    with ``"candidates"`` each live candidate searches its own game (all with the same
    seed: common random numbers); ``obstacles``: the traffic the searches check."""
    tr = {"obstacles": obstacles, "t_root": t_root}
    if est.cfg.searches == "estimate":
        return est.decision(first_move(e, replace(o, gamma=est.estimate), cfg, ranges,
                                       iterations, seed, **tr)[1])
    m, a = len(est.gammas), cfg.n_actions

    def own_game(i: int):  # candidate i's search of its own game: (R [A], se [A], lambda)
        g = float(est.gammas[i])
        stats = first_move(e, replace(o, gamma=g), cfg, ranges, iterations, seed, **tr)[1]
        return (*stats.values(g), evidence(stats.ego, stats.ego_noise))

    values, se = np.full((m, a), np.nan), np.full((m, a), np.nan)
    lam = np.zeros(m)
    for i in np.flatnonzero(est.live):
        values[i], se[i], lam[i] = own_game(i)
    w = est.weights * est.live
    return values, se, float(w @ lam / w.sum())


def _decide(loop: _Loop, k: int, st: np.ndarray, rec: Recorder):
    """Both agents' step and the ego's inference search at step ``k``: ``(actions [2],
    (values, se, lambda), inferred [N, 2], predicted [N, 2] or None, ms, near)``
    (``near``: the traffic vehicles within reach of the ego's plan)."""
    cfg, sim, est = loop.cfg, loop.sim, loop.est
    t_now = k * sim.sim_dt
    ms = {}
    tr = {"obstacles": loop.seen.at(k), "t_root": t_now}
    # the ego: its prediction of the opponent, its plan with the estimate
    t0 = time.perf_counter()
    e, o = loop.agents(st, est.estimate)
    pred_o = loop.prediction(1, st, t_now, rec.rec)
    ego_plan = plan([e, o], cfg, "ph-mcts", _ranges(pred_o, o, cfg, 1), "heuristic",
                    sim.iterations, loop.step_seed(k, 0), **tr)
    loop.plans[0] = np.asarray(ego_plan.ego_actions)
    ego_ms = (time.perf_counter() - t0) * 1000
    # the opponent: its prediction of the ego, its plan with its true gamma
    t0 = time.perf_counter()
    e, o = loop.agents(st, loop.opponent.gamma)
    t1 = time.perf_counter()
    pred_e = loop.prediction(0, st, t_now, rec.rec)
    pred_e_ms = (time.perf_counter() - t1) * 1000
    ranges_e = _ranges(pred_e, e, cfg, 0)
    opp_plan = plan([e, o], cfg, "ph-mcts", ranges_e, "heuristic", sim.iterations,
                    loop.step_seed(k, 1), **tr)
    ms["opponent_step_ms"] = (time.perf_counter() - t0) * 1000
    # the ego's inference: the opponent's game, guided by a prediction of the ego
    t0 = time.perf_counter()
    if loop.heuristic.kind == "noisy-gt":  # the expectation of the opponent's view
        ranges_e = _ranges(_expected_noisy_plan(loop.g0, cfg, 0, st, loop.plans[0],
                                                sim.noise_m, t_now), e, cfg, 0)
    elif loop.heuristic.kind == "learned":  # the ego would compute the same prediction
        ego_ms += pred_e_ms  # (deterministic, so it is computed once and timed for both)
    x = _law_input(loop, k, e, o, ranges_e, tr)
    if loop.law is not None:  # the learned law: every candidate in one call
        decision = law_decision(loop.law, x, est.gammas, e.gamma, cfg.n_actions)
    else:
        decision = inference_values(e, o, cfg, ranges_e, est,
                                    sim.inference.iterations or sim.iterations,
                                    loop.seed * 1_000_003 + 500_000 + k, **tr)
    ms["inference_ms"] = (time.perf_counter() - t0) * 1000
    if loop.on_state is not None:
        loop.on_state(GameState(k, e, o, ranges_e, tr["obstacles"], t_now, x,
                                cfg.actions.index(opp_plan.opponent_actions[0]),
                                est.weights.copy()))
    ms["ego_step_ms"] = ego_ms + ms["inference_ms"]
    loop.plans[1] = np.asarray(opp_plan.opponent_actions)
    predicted = None if pred_o is None else pred_o.resample(cfg.dt, cfg.horizon).most_likely()
    return ((loop.plans[0][0], loop.plans[1][0]), decision, ego_plan.opponent_xy[1:],
            predicted, ms, ego_plan.near_ids)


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


def _observe(loop: _Loop, decision, v_then: float, v_now: float) -> float:
    """The inference update from the opponent's speed ``window`` steps ago and now;
    returns the weight ``kappa lambda`` the observation got."""
    span = loop.sim.inference.window * loop.sim.sim_dt
    return loop.est.observe(decision, v_then, v_now, span, loop.opponent.vmax,
                            loop.cfg.actions)


def _warm_up(loop: _Loop, st: np.ndarray) -> None:
    """One untimed, throw-away search and prediction before the loop, so that the step
    timings measure steps, not numba's loading of its compiled kernels or the
    predictor's first call (a real-time system does this at start-up)."""
    e, o = loop.agents(st, loop.opponent.gamma)
    plan([e, o], loop.cfg, "ph-mcts", None, "none", 50, 0)
    if loop.heuristic.kind == "learned":
        probe = Recorder(loop.cfg.horizon)
        probe.state(0.0, st, _poses(loop.g0, st), loop.est.estimate)
        loop.heuristic.predict(1, probe.rec)


def simulate(ego: Agent, opponent: Agent, s_ip: tuple[float, float], cfg: PlannerConfig,
             sim: SimConfig, heuristic: LoopHeuristic | None = None, seed: int = 0,
             traffic: LoopTraffic | None = None, *, observer: Observer | None = None,
             law: OpponentLaw | None = None, on_state: StateHook | None = None
             ) -> SimResult:
    """Runs the closed loop from the agents' states; ``ego.gamma``/``opponent.gamma`` are
    the true gammas; ``traffic``: the replayed vehicles and the planners' view of them
    (:mod:`planner.loop.loop_traffic`; none by default); ``observer``: sees every inference
    update (for studies of the inference, e.g. ``experiment opponent-model``); ``law``:
    the learned law of the opponent's first action, required with
    ``sim.inference.law == "learned"`` and only there (:mod:`planner.inference.law`);
    ``on_state``: sees the opponent's game at every step (:class:`GameState`)."""
    if (sim.inference.law == "learned") != (law is not None):
        raise ValueError("a law is needed for the learned law source, and only there")
    loop = _Loop(ego, opponent, cfg, sim, heuristic or LoopHeuristic(), seed,
                 s_ip=tuple(s_ip), law=law, on_state=on_state)
    traffic = traffic or LoopTraffic()
    loop.seen = TrafficSeen(traffic)
    world = TrafficWorld(traffic, ((ego.length, ego.width), (opponent.length, opponent.width)),
                         sim.sim_dt)
    steps = int(round(sim.duration_s / sim.sim_dt))
    outcome = Outcome(((ego.length, ego.width), (opponent.length, opponent.width)), s_ip,
                      (ego.path.length, opponent.path.length), steps)
    rec = Recorder(cfg.horizon)
    st = loop.g0.state0.reshape(-1).copy()  # (sE, vE, sO, vO)
    _warm_up(loop, st)
    decisions = []
    for k in range(steps + 1):
        poses = _poses(loop.g0, st)
        rec.state(k * sim.sim_dt, st, poses, loop.est.estimate)
        world.observe(k, poses, st[[1, 3]])
        if outcome.observe(k, st, poses):
            break
        acts, decision, inferred, predicted, ms, near = _decide(loop, k, st, rec)
        decisions.append(decision)
        rec.decision(list(acts), inferred, predicted, ms, near)
        st[0], st[1] = advance(st[0], st[1], acts[0], sim.sim_dt, ego.vmax)
        st[2], st[3] = advance(st[2], st[3], acts[1], sim.sim_dt, opponent.vmax)
        r = sim.inference.window
        if len(decisions) >= r:  # the opponent's speed r steps ago, differentiated
            v_then = rec.rec["v"][-r][1]
            rec.evidence(_observe(loop, decisions[-r], v_then, st[3]))
            if observer is not None:
                observer(k, decisions[-r], v_then, float(st[3]), cfg.actions.index(acts[1]))
        else:
            rec.evidence(0.0)
    return rec.result((ego.gamma, opponent.gamma), outcome, world)
