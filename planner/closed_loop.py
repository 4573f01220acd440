"""Closed-loop simulation: both agents planned by PH-MCTS every simulation step.

**Each agent's game.** Both plan the same Stackelberg game on their own reference paths:
the ego (the vehicle with right of way) is the leader, moving first in every step of the
tree, the opponent the follower — in the ego's tree and in the opponent's own tree.

* The ego plans with its true gamma and its *current estimate* of the opponent's gamma
  (:class:`~planner.inference.GammaEstimator`, updated every step from the opponent's
  observed motion); its heuristic predicts the opponent (confidence ranges on the
  opponent's layers, the paper's case).
* The opponent plans knowing the ego's gamma and its own; its heuristic predicts the
  ego (ranges on the ego's layers).

Both execute the first planned acceleration for one step of ``sim_dt`` (0.1 s) and plan
again. **Inference:** at every step the ego also searches the opponent's game once per
live candidate gamma (same state, the opponent's ranges on the ego: the same learned
prediction the opponent gets, or the ego's own fresh noisy draw of its plan), and the
next observed opponent acceleration updates the posterior
(:mod:`planner.inference`).

Heuristics (``heuristic``): a callable ``predict(who, record) -> Prediction`` (the
composition root passes the learned predictor run on the simulated histories), or
``"noisy-plan"`` — the closed-loop analogue of the paper's noisy ground truth: the other
agent's latest plan re-simulated from its current state, N(0, 0.4^2) m per point, K = 6
(before any plan exists, constant velocity), or ``None``.

**Joint prediction in the loop.** Every step records the opponent's positions at the
planning steps in the ego's joint plan (the *inferred* trajectory) and the most probable
mode of the ego's heuristic about the opponent (the *prediction*);
:meth:`SimResult.joint_errors` compares both with where the simulated opponent then was
(paper Fig. comparison, which was measured in closed loop).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from data.errors import DataError
from data.prediction import Prediction

from .config import PlannerConfig
from .dynamics import advance, boxes_overlap, pose
from .game import Agent, game_arrays, ranges_from_prediction
from .inference import GammaEstimator, InferenceConfig, opponent_values
from .plan import plan

PRESETS = {
    "courteous-ego": (0.2, 0.9),       # a courteous ego against an egoistic opponent
    "courteous-opponent": (0.9, 0.2),  # the reverse
    "both-egoistic": (1.0, 0.8),       # both egoistic, the ego more so
}


@dataclass(frozen=True)
class SimConfig:
    duration_s: float = 8.0
    sim_dt: float = 0.1
    iterations: int = 30000
    noise_m: float = 0.4
    inference: InferenceConfig = field(default_factory=InferenceConfig)

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and 0 < self.sim_dt <= 0.5 and self.iterations >= 1):
            raise DataError("duration_s > 0, 0 < sim_dt <= 0.5 and iterations >= 1 required")


@dataclass(frozen=True)
class SimResult:
    """Per step ``t [n]``; ``s, v, a [n, 2]`` (ego, opponent); ``xy [n, 2, 2]``;
    ``heading [n, 2]``; ``gamma_estimate [n]`` (the ego's estimate of the opponent);
    ``inferred_xy [n, N, 2]`` (the opponent's positions at the planning steps in the
    ego's joint plan) and ``predicted_xy [n, N, 2]`` (the most probable mode of the ego's
    heuristic about the opponent), NaN where there is none (the last step)."""

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    gamma_estimate: np.ndarray
    inferred_xy: np.ndarray
    predicted_xy: np.ndarray
    gamma_ego: float
    gamma_opponent: float
    collision: bool
    min_distance_m: float
    first_through: str
    s_ip: tuple[float, float]

    def converged_at_s(self, tol: float = 0.1) -> float | None:
        """First time from which the estimate stays within ``tol`` of the truth."""
        ok = np.abs(self.gamma_estimate - self.gamma_opponent) <= tol + 1e-9
        if not ok[-1]:
            return None
        bad = np.flatnonzero(~ok)
        i = 0 if len(bad) == 0 else bad[-1] + 1
        return float(self.t[i])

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


def loop_joint(res: SimResult, cfg: PlannerConfig, sim: SimConfig) -> dict:
    """``{"inferred" | "prediction": {"ADE", "FDE"} or None}``: the means over the loop of
    :meth:`SimResult.joint_errors` (``None`` when no step's horizon was simulated)."""
    d = res.joint_errors(int(round(cfg.dt / sim.sim_dt)))
    return {k: {"ADE": round(float(v.mean()), 4), "FDE": round(float(v[:, -1].mean()), 4)}
            if len(v) else None for k, v in d.items()}


def _pose(g, idx: int, s: float):
    p, ds = (g.path_e, g.dims[0]) if idx == 0 else (g.path_o, g.dims[1])
    return pose(p, ds, s)


def _noisy_plan(g, cfg: PlannerConfig, who: int, st: np.ndarray, plan_actions, rng,
                noise_m: float, t_now: float, agent_id: int) -> Prediction:
    s, v = st[2 * who], st[2 * who + 1]
    vmax = g.vmax[who]
    acts = plan_actions if plan_actions is not None else np.zeros(cfg.horizon)
    pts = []
    for a in acts:
        s, v = advance(s, v, a, cfg.dt, vmax)
        pts.append(_pose(g, who, s)[:2])
    return Prediction.from_ground_truth(np.asarray(pts), cfg.dt, t_now, agent_id, rng, 6,
                                        noise_m)


def _prediction(heuristic, about: int, g0, cfg: PlannerConfig, st, plans, rng, sim,
                t_now: float, rec) -> Prediction | None:
    """The heuristic's prediction of agent ``about`` (0 ego, 1 opponent), or ``None``."""
    if heuristic == "noisy-plan":
        return _noisy_plan(g0, cfg, about, st, plans[about], rng, sim.noise_m, t_now, about)
    return heuristic(about, rec) if callable(heuristic) else None


def _candidate_values(e: Agent, o: Agent, cfg: PlannerConfig, ranges, est: GammaEstimator,
                      iterations: int, seed: int) -> np.ndarray:
    """``R [M, A]``: for each live candidate gamma, the opponent's action values in its
    own game planned from the current state with ``iterations`` iterations
    (:func:`planner.inference.opponent_values`); NaN rows for pruned candidates. All
    candidates search with the same seed (common random numbers), so their values
    differ by what gamma changes, not by the searches' own noise."""
    out = np.full((len(est.gammas), cfg.n_actions), np.nan)
    for i in np.flatnonzero(est.live):
        res, tree = plan(e, replace(o, gamma=float(est.gammas[i])), cfg, "ph-mcts", ranges,
                         "heuristic", iterations, seed, return_tree=True)
        out[i] = opponent_values(tree, cfg, cfg.actions.index(res.ego_actions[0]))
    return out


def simulate(ego: Agent, opponent: Agent, s_ip: tuple[float, float], cfg: PlannerConfig,
             sim: SimConfig, heuristic=None, seed: int = 0) -> SimResult:
    """Runs the closed loop from the agents' states. ``ego.gamma``/``opponent.gamma`` are
    the true gammas; a callable heuristic gets the record so far (lists ``t``, ``s``,
    ``v``, ``xy``, ``heading`` per step)."""
    rng = np.random.default_rng(seed)
    est = GammaEstimator(sim.inference)
    g0 = game_arrays(ego, opponent, cfg)
    st = g0.state0.copy()
    steps = int(round(sim.duration_s / sim.sim_dt))
    rec = {k: [] for k in ("t", "s", "v", "a", "xy", "heading", "gamma", "inferred",
                           "predicted")}
    none = np.full((cfg.horizon, 2), np.nan)
    plans = {0: None, 1: None}
    decisions = []  # the candidates' action values [M, A] at each step
    collision, first = False, "none"
    hl = [(ego.length / 2, ego.width / 2), (opponent.length / 2, opponent.width / 2)]
    for k in range(steps + 1):
        t_now = k * sim.sim_dt
        poses = [_pose(g0, 0, st[0]), _pose(g0, 1, st[2])]
        rec["t"].append(t_now)
        rec["s"].append(st[[0, 2]].copy())
        rec["v"].append(st[[1, 3]].copy())
        rec["xy"].append([p[:2] for p in poses])
        rec["heading"].append([p[2] for p in poses])
        rec["gamma"].append(est.estimate)
        if boxes_overlap(*poses[0], *hl[0], *poses[1], *hl[1]):
            collision = True
        if first == "none" and (st[0] >= s_ip[0] or st[2] >= s_ip[1]):
            first = "ego" if st[0] >= s_ip[0] else "opponent"
        if k == steps or st[0] >= ego.path.length - 1 or st[2] >= opponent.path.length - 1:
            rec["a"].append([0.0, 0.0])
            break
        acts = []
        for who in (0, 1):
            ge = ego.gamma
            go = est.estimate if who == 0 else opponent.gamma
            e = Agent(ego.path, float(st[0]), float(st[1]), ego.length, ego.width, ge, ego.vmax)
            o = Agent(opponent.path, float(st[2]), float(st[3]), opponent.length,
                      opponent.width, go, opponent.vmax)
            other = 1 - who
            pred = _prediction(heuristic, other, g0, cfg, st, plans, rng, sim, t_now, rec)
            ranges = (ranges_from_prediction(pred, o if other == 1 else e, cfg, agent=other)
                      if pred is not None else None)
            res = plan(e, o, cfg, "ph-mcts", ranges, "heuristic", sim.iterations,
                       seed * 1_000_003 + 2 * k + who)
            plans[who] = np.asarray(res.ego_actions if who == 0 else res.opponent_actions)
            acts.append(plans[who][0])
            if who == 0:
                rec["inferred"].append(res.opponent_xy[1:])
                rec["predicted"].append(none if pred is None else
                                        pred.resample(cfg.dt, cfg.horizon).most_likely())
            else:
                if heuristic == "noisy-plan":  # the ego's own draw of the opponent's view
                    ranges = ranges_from_prediction(_prediction(
                        heuristic, 0, g0, cfg, st, plans, rng, sim, t_now, rec), e, cfg, agent=0)
                decisions.append(_candidate_values(
                    e, o, cfg, ranges, est, sim.inference.iterations or sim.iterations,
                    seed * 1_000_003 + 500_000 + k))
        rec["a"].append(acts)
        st[0], st[1] = advance(st[0], st[1], acts[0], sim.sim_dt, ego.vmax)
        st[2], st[3] = advance(st[2], st[3], acts[1], sim.sim_dt, opponent.vmax)
        r = sim.inference.window
        if len(decisions) >= r:  # the opponent's speed r steps ago, differentiated
            v_then, span = rec["v"][-r][1], r * sim.sim_dt
            shown = [(advance(0.0, v_then, a, span, opponent.vmax)[1] - v_then) / span
                     for a in cfg.actions]  # what each action would have read as
            est.update(est.likelihood(decisions[-r], shown, (st[3] - v_then) / span))
    xy = np.asarray(rec["xy"], dtype=float)
    dist = np.hypot(*(xy[:, 0] - xy[:, 1]).T)
    pad = [none] * (len(rec["t"]) - len(rec["inferred"]))
    return SimResult(np.asarray(rec["t"]), np.asarray(rec["s"]), np.asarray(rec["v"]),
                     np.asarray(rec["a"], dtype=float), xy, np.asarray(rec["heading"]),
                     np.asarray(rec["gamma"]), np.asarray(rec["inferred"] + pad),
                     np.asarray(rec["predicted"] + pad), ego.gamma, opponent.gamma,
                     collision, float(dist.min()), first, s_ip)
