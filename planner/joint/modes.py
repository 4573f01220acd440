"""The game's joint modes: the predictor's mode pairs rescored by the game, then the
``k`` that cover its law (issue 28).

The learned predictor gives each of the pair's drivers ``K`` marginal modes (the leader
``L``, who moves first in the game, modes ``i`` with probabilities ``p_i``; the follower
``F``, modes ``j``, ``q_j``). Every pair ``(i, j)`` is a joint future; the game scores it
with its own rules (:mod:`planner.game`):

* each driver's egoism along its mode on the planner's grid (``N`` steps of ``dt``):
  ``eg = sum_t [theta_c exp(-alpha a_t^2) + theta_p (1 - exp(-beta v_t^2))] / (N sum
  theta)``, the speeds ``v_t`` and accelerations ``a_t`` read off the mode's positions
  (from the present position and speed);
* the rewards ``R_L(i, j) = gamma_L eg_L(i) + (1 - gamma_L) eg_F(j)``, ``R_F`` likewise;
  a joint mode whose boxes (grown by the collision margin) overlap at a step of the
  prediction is unsafe and scores 0 for both (Algorithm 1's unsafe roll-out);
* a Stackelberg quantal response with the predictor as its prior: the follower answers
  the leader's mode, the leader anticipates the answer,

.. math::

    p(j \\mid i) \\propto q_j\\, e^{\\lambda R_F(i, j)},\\qquad
    p(i) \\propto p_i\\, e^{\\lambda \\sum_j p(j \\mid i) R_L(i, j)},\\qquad
    p(i, j) = p(i)\\, p(j \\mid i).

``lambda`` (per unit reward; rewards lie in [0, 1]) is the drivers' rationality: 0
gives back the product of marginals, a large one all but removes colliding pairs and
tilts each driver towards its more rewarding modes. It is fitted once by the joint NLL
on training pairs (``docs/design.md``), never on the evaluation pairs. Only the
probabilities change: the modes are the predictor's, so the joint prediction is as
sharp as the marginals and never leaves them. Of the ``K_L K_F`` pairs, :func:`cover`
keeps ``k`` that cover the law (:func:`joint_modes`: the game's joint prediction).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from data.joint_metrics import JointPrediction, mode_overlaps
from data.joint_select import greedy_cover
from data.prediction import Prediction

from ..game.config import PlannerConfig

RATIONALITY = 4.0  # lambda, fitted on FT training pairs: see docs/design.md


class Present(NamedTuple):
    """The pair at the prediction time, leader first: positions ``start [2, 2]`` (m),
    headings ``heading0 [2]`` (rad), speeds ``v0 [2]`` (m/s) and ``sizes`` ((length,
    width) m per driver)."""

    start: np.ndarray
    heading0: np.ndarray
    v0: np.ndarray
    sizes: tuple


def mode_egoism(pred: Prediction, start: np.ndarray, v0: float,
                cfg: PlannerConfig) -> np.ndarray:
    """``[K]``: each mode's egoism in [0, 1] on the planner's grid (``start [2]`` m and
    ``v0`` m/s: the driver's present position and speed)."""
    return points_egoism(pred.resample(cfg.dt, cfg.horizon).modes, start, v0, cfg)


def points_egoism(pts: np.ndarray, start: np.ndarray, v0: float,
                  cfg: PlannerConfig) -> np.ndarray:
    """``[K]``: :func:`mode_egoism` of ``K`` trajectories already on the planner's grid
    (``pts [K, N, 2]``, the positions at ``dt, 2 dt, ...``)."""
    k = len(pts)
    prev = np.concatenate([np.broadcast_to(start, (k, 1, 2)), pts[:, :-1]], 1)
    v = np.linalg.norm(pts - prev, axis=-1) / cfg.dt  # [K, N]
    a = np.diff(np.concatenate([np.full((k, 1), v0), v], 1), axis=1) / cfg.dt
    r = cfg.reward
    eg = (r.theta[0] * np.exp(-r.alpha * a ** 2)
          + r.progress_weights(cfg.horizon) * (1 - np.exp(-r.beta * v ** 2)))
    return eg.sum(1) / cfg.reward_scale


class ModeScores(NamedTuple):
    """What the game's law reads of a pair's mode pairs, whatever the courtesies: the
    product of marginals ``prior`` (``K_L K_F`` joint modes, the leader's index slowest),
    the marginals' probabilities ``p_l [K_L]``, ``p_f [K_F]``, ``safe [K_L, K_F]`` (no
    overlap of the grown boxes) and each driver's mode egoism ``eg_l [K_L]``, ``eg_f
    [K_F]``."""

    prior: JointPrediction
    p_l: np.ndarray
    p_f: np.ndarray
    safe: np.ndarray
    eg_l: np.ndarray
    eg_f: np.ndarray


def mode_scores(leader: Prediction, follower: Prediction, now: Present,
                cfg: PlannerConfig) -> ModeScores:
    """The :class:`ModeScores` of the pair ``now``."""
    start, heading0, v0, sizes = now
    prior = JointPrediction.from_marginals([leader, follower])
    safe = ~mode_overlaps(prior, start, heading0, grown(sizes, cfg)).reshape(leader.k,
                                                                            follower.k)
    return ModeScores(prior, leader.probs, follower.probs, safe,
                      mode_egoism(leader, start[0], float(v0[0]), cfg),
                      mode_egoism(follower, start[1], float(v0[1]), cfg))


def grown(sizes, cfg: PlannerConfig) -> list[tuple[float, float]]:
    """Vehicle ``sizes`` ``(length, width)`` grown by the collision margin on every side:
    the boxes the game's safety tests."""
    g = 2 * cfg.collision_margin_m
    return [(float(length) + g, float(width) + g) for length, width in sizes]


def game_law(scores: ModeScores, gammas=(0.5, 0.5),
             rationality: float = RATIONALITY) -> np.ndarray:
    """``p(i, j) [K_L K_F]``: the quantal response of the module docstring at courtesies
    ``gammas`` (leader, follower)."""
    if rationality < 0:
        raise ValueError("the rationality lambda must be >= 0")
    safe, eg_l, eg_f, p_l, p_f = (scores.safe, scores.eg_l, scores.eg_f, scores.p_l,
                                  scores.p_f)
    g_l, g_f = gammas
    r_l = safe * (g_l * eg_l[:, None] + (1 - g_l) * eg_f[None, :])
    r_f = safe * (g_f * eg_f[None, :] + (1 - g_f) * eg_l[:, None])
    answer = p_f[None, :] * np.exp(rationality * (r_f - r_f.max(1, keepdims=True)))
    answer /= answer.sum(1, keepdims=True)  # p(j | i)  [K_L, K_F]
    value = (answer * r_l).sum(1)
    lead = p_l * np.exp(rationality * (value - value.max()))
    return ((lead / lead.sum())[:, None] * answer).reshape(-1)


def game_joint(leader: Prediction, follower: Prediction, now: Present, cfg: PlannerConfig,
               *, gammas=(0.5, 0.5), rationality: float = RATIONALITY) -> JointPrediction:
    """The game's law over the ``K_L x K_F`` mode pairs (see the module docstring) of the
    pair ``now`` with courtesies ``gammas`` (leader, follower)."""
    scores = mode_scores(leader, follower, now, cfg)
    prior = scores.prior
    return JointPrediction(prior.modes, game_law(scores, gammas, rationality), prior.covs,
                           prior.dt, prior.t0)


def cover(jp: JointPrediction, k: int) -> JointPrediction:
    """``k`` joint modes that cover ``jp``'s law: chosen greedily to minimise the expected
    distance ``sum_j p_j min_{s in S} D(j, s)`` from a mode drawn by ``jp`` to the nearest
    chosen one, ``D`` the mean over agents of the final displacement between two joint
    modes; each chosen mode carries the mass of the modes nearest to it. (The ``k`` most
    probable modes of a product of marginals repeat the likeliest mode of one agent with
    the others' alternatives; the minimum over ``k`` modes rewards covering instead.)"""
    if jp.j <= k:
        return jp
    final = jp.modes[:, :, -1]  # [J, A, 2]
    dist = np.linalg.norm(final[:, None] - final[None, :], axis=-1).mean(-1)  # [J, J]
    chosen = greedy_cover(jp.probs, dist, k)
    owner = np.asarray(chosen)[np.argmin(dist[:, chosen], axis=1)]
    mass = np.array([jp.probs[owner == c].sum() for c in chosen])
    return JointPrediction(jp.modes[chosen], mass / mass.sum(), jp.covs[chosen], jp.dt,
                           jp.t0)


def joint_modes(leader: Prediction, follower: Prediction, now: Present, cfg: PlannerConfig,
                *, gammas=(0.5, 0.5), k: int = 6,
                rationality: float = RATIONALITY) -> JointPrediction:
    """The game's joint prediction: :func:`game_joint`, then the ``k`` modes that
    :func:`cover` it."""
    return cover(game_joint(leader, follower, now, cfg, gammas=gammas,
                            rationality=rationality), k)
