"""The opponent's law of its first action, as a plain-array contract: the game's features,
the learned law's callback and the searches that label it (torch-free).

**The law.** The inference (:mod:`planner.inference.inference`) needs, for every candidate gamma,
the probability ``pi_ij = P(a_j | x, gamma^i, gamma_E)`` that the opponent, planning its
own game from the state ``x`` (its search, its budget, its heuristic, the ego's gamma
known to it), takes the first action ``j``. Its search is a random process (the seed),
so this is a law over seeds, not the argmax of one search. An :class:`OpponentLaw` gives
it for all candidates in one call from the features below; the composition root wires in
a learned one (:mod:`models.law_net`, trained offline on the planner's own searches by
``phmcts train-law``), so the planner never imports torch.

**Features** ``x [F]`` (:func:`law_features`, :data:`FEATURES`), in path coordinates so
that nothing ties them to one roundabout's layout: both agents' distance along their
paths to the interaction point, speeds, speed limits and times to arrive at the present
speed; the crossing angle at the point; the boxes' summed length; the path left; the
prediction of the ego that the opponent's search is guided by, as its probability-weighted
progress ``s_t - s_0``, speed ``v_t`` and along-path spread at each planning step ``t =
1..N`` (the confidence ranges in ``(s, v)``) and its modes' likeliest, least and most
progress at the last step; the nearest non-reactive vehicle ahead on each path at the
root time (gap and speed); per agent and step, how far ahead the nearest stretch of its
path lies that the traffic can reach then (the intervals the game compiles); and, per
action of the opponent held over the horizon, how close it would come to the ego as
predicted and what egoism it would earn: the game's constraint and reward in a form no
layout owns. Lengths in metres over 20, speeds in m/s
over 10, times in seconds over 4: every feature is O(1).

**Labels** (:func:`first_move`): one search of the opponent's game at a given gamma and
seed returns the first action the opponent would take (its plan's first acceleration,
below the ego's first planned action) and the :class:`~planner.search.ActionStats`
of its first move there (visits, mean egoisms and errors).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from ..game.config import PlannerConfig
from ..game.dynamics import uniform_path
from ..game.game import Agent
from ..game.ranges import Ranges
from ..game.traffic import traffic_arrays
from ..search.extraction import ActionStats, action_stats
from ..search.plan import plan

HORIZON = 5  # the planner's default horizon; the features describe that many steps
FEATURES = (
    ("d_ip_opponent", "opponent's distance to the interaction point / 20 m"),
    ("d_ip_ego", "ego's distance to the interaction point / 20 m"),
    ("v_opponent", "opponent's speed / 10 m/s"),
    ("v_ego", "ego's speed / 10 m/s"),
    ("vmax_opponent", "opponent's speed limit / 10 m/s"),
    ("vmax_ego", "ego's speed limit / 10 m/s"),
    ("tta_opponent", "opponent's time to the point at its speed, clipped to +-8 s, / 4 s"),
    ("tta_ego", "ego's time to the point at its speed, clipped to +-8 s, / 4 s"),
    ("cos_crossing", "cosine of the angle between the paths at the point"),
    ("lengths", "the two boxes' summed length / 10 m"),
    ("left_opponent", "opponent's path left, capped at 60 m, / 60 m"),
    ("left_ego", "ego's path left, capped at 60 m, / 60 m"),
) + tuple((f"pred_ds_{t}", f"predicted ego progress at step {t} / 20 m")
          for t in range(1, HORIZON + 1)) + tuple(
    (f"pred_v_{t}", f"predicted ego speed at step {t} / 10 m/s") for t in range(1, HORIZON + 1)
) + tuple((f"pred_sd_{t}", f"predicted ego along-path spread at step {t} / 5 m")
          for t in range(1, HORIZON + 1)) + (
    ("has_prediction", "1 with a prediction of the ego, else 0 (its features then 0)"),
    ("gap_ahead_opponent", "nearest vehicle ahead on the opponent's path, capped 40 m, / 40"),
    ("speed_ahead_opponent", "its speed / 10 m/s (0: none)"),
    ("gap_ahead_ego", "nearest vehicle ahead on the ego's path, capped 40 m, / 40"),
    ("speed_ahead_ego", "its speed / 10 m/s (0: none)"),
    ("pred_ds_top", "the likeliest mode's ego progress at the last step / 20 m"),
    ("pred_ds_min", "the least ego progress of any mode at the last step / 20 m"),
    ("pred_ds_max", "the most ego progress of any mode at the last step / 20 m"),
) + tuple((f"blocked_{who}_{t}", f"{who}'s arc ahead to the nearest stretch of its path "
           f"that traffic can reach in step {t}, capped 40 m, / 40")
          for who in ("opponent", "ego") for t in range(1, HORIZON + 1)) + tuple(
    (f"gap_{j}_{kind}", f"holding action {j}: the closest the two centres come within the "
     f"horizon, the ego as predicted ({kind} over its modes), capped 20 m, / 20")
    for j in range(6) for kind in ("mean", "min")) + tuple(
    (f"egoism_{j}", f"holding action {j}: the opponent's egoism over the horizon / N")
    for j in range(6))
N_PROBE_ACTIONS = 6  # the per-action features describe the default action set
N_FEATURES = len(FEATURES)
AHEAD_M = 40.0  # how far ahead a vehicle counts
LANE_M = 2.5  # lateral offset from a path within which a vehicle is on it


class OpponentLaw(Protocol):
    """``probe_iterations``: the budget of the probe search whose statistics the law
    reads after :data:`FEATURES` (:mod:`planner.inference.probing`; 0: none, the features
    alone)."""

    probe_iterations: int

    def __call__(self, features: np.ndarray, gammas: np.ndarray, gamma_ego: float
                 ) -> np.ndarray:
        """``pi [M, A]``: each candidate ``gammas [M]``'s law of the opponent's first
        action from the game's ``features [F]`` and the ego's gamma (rows sum to 1)."""


class LawDecision(NamedTuple):
    """A decision read from a law: ``pi [M, A]`` and its evidence weight ``lam``."""

    pi: np.ndarray
    lam: float = 1.0


def _tta(d: float, v: float) -> float:
    return float(np.clip(d / max(v, 1.0), -8.0, 8.0)) / 4.0


def _prediction(e: Agent, ranges: Ranges | None) -> np.ndarray:
    """``[3 N + 4]``: the prediction of the ego as progress, speed and spread per step
    (``3 N``), whether there is one (``1``), and the likeliest, least and most progress
    of its modes at the last step (``3``); all 0 without one. World-position ranges
    (``range_space="xy"``) are projected on the ego's path, their speeds differenced
    over the default 0.5 s step."""
    out = np.zeros(3 * HORIZON + 4)
    if ranges is None or ranges.k == 0:
        return out
    p = ranges.probs / ranges.probs.sum()
    n = min(HORIZON, ranges.mean.shape[1])
    if ranges.space == "sv":
        s, v = ranges.mean[:, :n, 0], ranges.mean[:, :n, 1]
        var = np.linalg.inv(ranges.inv[:, :n].reshape(-1, n, 2, 2))[..., 0, 0]
    else:  # world positions: projected on the ego's path, speeds by difference
        s, _ = e.path.project(ranges.mean[:, :n], s_hint=np.full(ranges.mean[:, :n, 0].shape,
                                                                 e.s0), window_m=40.0)
        v = np.diff(np.concatenate([np.full((len(s), 1), e.s0), s], 1), axis=1) / 0.5
        cov = np.linalg.inv(ranges.inv[:, :n].reshape(-1, n, 2, 2))
        var = 0.5 * (cov[..., 0, 0] + cov[..., 1, 1])
    mean_s = p @ s
    spread = p @ np.maximum(var, 0.0) + p @ (s - mean_s) ** 2
    out[:n] = (mean_s - e.s0) / 20.0
    out[HORIZON:HORIZON + n] = (p @ v) / 10.0
    out[2 * HORIZON:2 * HORIZON + n] = np.sqrt(spread) / 5.0
    out[3 * HORIZON] = 1.0
    last = (s[:, -1] - e.s0) / 20.0
    out[3 * HORIZON + 1:] = last[np.argmax(p)], last.min(), last.max()
    return out


def _blocked(e: Agent, o: Agent, cfg: PlannerConfig, obstacles, t_root: float,
             paths=None) -> np.ndarray:
    """``[2 N]``: per agent (opponent, then ego) and planning step, the arc from its
    position to the nearest stretch of its path ahead that some vehicle of the traffic
    can reach in that step (the intervals the game compiles,
    :func:`planner.game.traffic_arrays`), capped at :data:`AHEAD_M`, over it;
    ``paths``: the two uniform paths ``[(path [5, n], ds)]``, opponent's first, where the
    caller has them compiled (:meth:`planner.game.GameArrays.path`)."""
    out = np.ones(2 * HORIZON)
    if not obstacles:
        return out
    agents = (o, e)
    paths = paths or [uniform_path(a.path.points)[:2] for a in agents]
    m = cfg.collision_margin_m
    radii = [float(np.hypot(a.length / 2 + m, a.width / 2 + m)) for a in agents]
    tr = traffic_arrays(obstacles, paths, [a.s0 for a in agents], [a.vmax for a in agents],
                        radii, cfg, t_root)
    for i, a in enumerate(agents):
        for t in range(min(HORIZON, cfg.horizon)):
            k = tr.count[i, t]
            lo = tr.lo[i, t, :k]
            ahead = lo[lo > a.s0 - 1.0] - a.s0  # stretches from behind it are not its own
            if len(ahead):
                out[i * HORIZON + t] = min(max(float(ahead.min()), 0.0), AHEAD_M) / AHEAD_M
    return out


def _ahead(agent: Agent, obstacles, t_root: float) -> tuple[float, float]:
    """``(gap / 40 m, speed / 10 m/s)`` of the nearest vehicle ahead on ``agent``'s path
    at ``t_root`` (``(1, 0)``: none within :data:`AHEAD_M`)."""
    best, speed = AHEAD_M, 0.0
    for ob in obstacles or ():
        xy, _, ok = ob.at(np.array([t_root, t_root + 0.1]))
        if not ok[0]:
            continue
        s, d = agent.path.project(xy[:1], s_hint=np.array([agent.s0 + AHEAD_M / 2]),
                                  window_m=AHEAD_M)
        gap = float(s[0]) - agent.s0
        if abs(float(d[0])) <= LANE_M and 0.0 < gap < best:
            best = gap
            speed = float(np.hypot(*(xy[1] - xy[0]))) / 0.1 if ok[1] else 0.0
    return best / AHEAD_M, speed / 10.0


def _ego_tracks(e: Agent, ranges: Ranges | None, times: np.ndarray, dt: float):
    """``(s [K, U], probs [K])``: the ego's predicted arc lengths at ``times [U]``
    (linear between the planning steps' range centres; constant speed without)."""
    if ranges is None or ranges.k == 0 or ranges.space != "sv":
        return (e.s0 + e.v0 * times)[None], np.ones(1)
    grid = dt * np.arange(ranges.mean.shape[1] + 1)
    s = np.stack([np.interp(times, grid, np.r_[e.s0, m[:, 0]]) for m in ranges.mean])
    return s, ranges.probs / ranges.probs.sum()


def held(s0: float, v0: float, accels: np.ndarray, times: np.ndarray, vmax: float):
    """``(s [A, U], v [A, U])`` after holding each acceleration ``accels [A]`` for
    ``times [U]`` s from ``(s0, v0)``, the speed kept in ``[0, vmax]`` (what
    :func:`planner.game.advance` gives step by step, in closed form)."""
    a, t = np.asarray(accels, dtype=float)[:, None], np.asarray(times, dtype=float)[None]
    safe_a = np.where(a == 0, 1.0, a)
    t_end = np.where(a > 0, np.maximum(vmax - v0, 0.0) / safe_a,
                     np.where(a < 0, v0 / -safe_a, np.inf))  # reaching vmax or 0
    tc = np.minimum(t, t_end)
    v_end = np.clip(v0 + a * tc, 0.0, vmax)
    s = s0 + v0 * tc + 0.5 * a * tc * tc + v_end * (t - tc)
    return s, np.broadcast_to(v_end, s.shape)


def _probes(e: Agent, o: Agent, ranges: Ranges | None, cfg: PlannerConfig) -> np.ndarray:
    """``[3 A]``: per action ``j`` of the default set, held over the horizon from the
    opponent's state (:func:`held`): the closest approach of the two centres to the ego
    as predicted (probability-weighted over its modes, and the closest of any mode),
    capped at 20 m, over 20; then the opponent's egoism of it (comfort plus progress at
    each planning step, :mod:`planner.game.config`) over the horizon's steps."""
    u = int(round(cfg.horizon * cfg.dt / cfg.substep_s))
    times = cfg.substep_s * np.arange(1, u + 1)
    s_e, probs = _ego_tracks(e, ranges, times, cfg.dt)
    xy_e = e.path.xy(s_e)  # [K, U, 2]
    acts = np.asarray(cfg.actions[:N_PROBE_ACTIONS], dtype=float)
    s_o, _ = held(o.s0, o.v0, acts, times, o.vmax)
    xy_o = o.path.xy(s_o)  # [A, U, 2]
    d = np.linalg.norm(xy_e[None] - xy_o[:, None], axis=-1).min(-1)  # [A, K]
    closest = np.minimum(d, 20.0) / 20.0
    gaps = np.stack([closest @ probs, closest.min(1)], 1)
    _, v = held(o.s0, o.v0, acts, cfg.dt * np.arange(1, cfg.horizon + 1), o.vmax)
    rw = cfg.reward
    score = (rw.theta[0] * np.exp(-rw.alpha * acts ** 2) * cfg.horizon
             + ((1 - np.exp(-rw.beta * v ** 2)) * rw.progress_weights(cfg.horizon)).sum(1))
    return np.concatenate([gaps.ravel(), score / cfg.reward_scale])


def law_features(e: Agent, o: Agent, s_ip: tuple[float, float], ranges: Ranges | None,
                 obstacles=None, t_root: float = 0.0, cfg: PlannerConfig | None = None,
                 paths=None) -> np.ndarray:
    """``x [F]`` (:data:`FEATURES`) of the opponent's game: the ego ``e`` and opponent
    ``o`` at their present states, the interaction point's arc lengths ``s_ip = (s_E,
    s_O)`` on their paths, the confidence ranges on the ego that guide the opponent's
    search (None: unguided) and the non-reactive vehicles at ``t_root``; ``paths``: the
    uniform paths, opponent's first, where the caller has compiled them."""
    d_e, d_o = s_ip[0] - e.s0, s_ip[1] - o.s0
    h_e = float(e.path.heading(np.clip(s_ip[0], 0.0, e.path.length)))
    h_o = float(o.path.heading(np.clip(s_ip[1], 0.0, o.path.length)))
    head = [d_o / 20.0, d_e / 20.0, o.v0 / 10.0, e.v0 / 10.0, o.vmax / 10.0, e.vmax / 10.0,
            _tta(d_o, o.v0), _tta(d_e, e.v0), float(np.cos(h_e - h_o)),
            (e.length + o.length) / 10.0, min(o.path.length - o.s0, 60.0) / 60.0,
            min(e.path.length - e.s0, 60.0) / 60.0]
    tail = [*_ahead(o, obstacles, t_root), *_ahead(e, obstacles, t_root)]
    pred = _prediction(e, ranges)
    cfg = cfg or PlannerConfig()
    x = np.concatenate([head, pred[:3 * HORIZON + 1], tail, pred[3 * HORIZON + 1:],
                        _blocked(e, o, cfg, obstacles, t_root, paths),
                        _probes(e, o, ranges, cfg)])
    assert x.shape == (N_FEATURES,)
    return x


def law_decision(law: OpponentLaw, features: np.ndarray, gammas: np.ndarray,
                 gamma_ego: float, n_actions: int) -> LawDecision:
    """The :class:`LawDecision` of ``law`` for every candidate (lambda 1: the law is the
    opponent's law over its seeds, so the candidates differ only where their laws do)."""
    pi = np.asarray(law(features, np.asarray(gammas, dtype=float), float(gamma_ego)),
                    dtype=float)
    if pi.shape != (len(gammas), n_actions):
        raise ValueError(f"the law gave shape {pi.shape}, expected "
                         f"{(len(gammas), n_actions)}")
    if not (np.all(np.isfinite(pi)) and np.all(pi >= 0)
            and np.allclose(pi.sum(1), 1.0, atol=1e-4)):
        raise ValueError("the law's rows must be finite, non-negative and sum to 1")
    return LawDecision(pi, 1.0)


def first_move(e: Agent, o: Agent, cfg: PlannerConfig, ranges: Ranges | None,
               iterations: int, seed: int, obstacles=None, t_root: float = 0.0
               ) -> tuple[int, ActionStats]:
    """``(j, stats)``: one search of the opponent's game (PH-MCTS guided by ``ranges`` on
    the ego; general MCTS without), the index of the first action its plan takes and the
    :class:`~planner.search.ActionStats` of its first move below the ego's first
    planned action (all NaN without a safe plan)."""
    res = plan([e, o], cfg, "ph-mcts", ranges, "heuristic", iterations, seed, keep_tree=True,
               obstacles=obstacles, t_root=t_root)
    first = cfg.actions.index(res.ego_actions[0]) if res.safe else -1
    node = int(res.tree.arrays.child[0, first]) if first >= 0 else -1
    return cfg.actions.index(res.opponent_actions[0]), action_stats(res.tree, node,
                                                                    cfg.n_actions)

