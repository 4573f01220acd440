"""The game as a re-scorer of a case's candidate joint modes (issue 47, method
``game_rescored``).

A case of ``N`` drivers has candidate joint modes ``modes [C, N, T, 2]`` (T steps of 0.1
s) from some joint predictor. The game reads each with its own rules, as the pair's
joint modes are read (:mod:`planner.joint.modes`), over all ``N`` drivers:

* **safety as the filter**: a candidate in which two drivers' boxes, grown by the
  collision margin, overlap at some step (headings along the motion) is unsafe; unsafe
  candidates get no weight unless every candidate is unsafe;
* **the law as the weights**: every driver's egoism along its trajectory on the
  planner's grid (:func:`planner.joint.modes.points_egoism`), each driver's reward at
  the courtesy ``gamma`` ``gamma eg_i + (1 - gamma) mean_{j != i} eg_j``, and the
  candidate's weight ``w_c ∝ prior_c exp(lambda mean_i R_i)`` (``lambda`` the pair
  game's rationality, fitted on FT training pairs, never on the cases);
* :func:`game_select` then keeps ``k`` candidates that cover that law
  (:func:`data.joint_select.greedy_cover`, ``D`` the mean over the scored drivers of the
  final displacement), as the pair's game keeps six of its 36 mode pairs — over the
  product's drawn joint modes (``game``) or over an ensemble of joint heads' pooled
  modes (``game_pooled``, where the heads' own choice is the same cover of their law
  without the game);
* :func:`game_repair` keeps a joint predictor's own modes and replaces only those the
  game finds unsafe, each by the safe candidate of most weight under the game's law not
  already kept: where no mode collides it changes nothing.
"""

from __future__ import annotations

import numpy as np

from data.joint_metrics import modes_overlap
from data.joint_select import greedy_cover, modes_distance

from ..game.config import PlannerConfig
from .modes import RATIONALITY, grown, points_egoism

STEP_S = 0.1


def unsafe(modes: np.ndarray, start: np.ndarray, heading0: np.ndarray, sizes,
           cfg: PlannerConfig) -> np.ndarray:
    """``[C]`` bool: two drivers' grown boxes overlap at some step (``start [N, 2]``,
    ``heading0 [N]``, ``sizes [N, 2]``; :func:`data.joint_metrics.modes_overlap`)."""
    return modes_overlap(modes, start, heading0, grown(sizes, cfg))


def game_weights(modes: np.ndarray, prior: np.ndarray, present: tuple, cfg: PlannerConfig,
                 gamma: float = 0.5, rationality: float = RATIONALITY) -> np.ndarray:
    """``[C]``: the law of the module docstring over the candidates (``present = (start
    [N, 2], heading0 [N], v0 [N], sizes [N, 2])``, the drivers' present states)."""
    start, heading0, v0, sizes = present
    eg = np.stack([grid_egoism(modes[:, i], start[i], v0[i], cfg)
                   for i in range(modes.shape[1])], 1)  # [C, N]
    others = (eg.sum(1, keepdims=True) - eg) / max(eg.shape[1] - 1, 1)
    reward = (gamma * eg + (1 - gamma) * others).mean(1)
    safe = ~unsafe(modes, start, heading0, sizes, cfg)
    w = np.asarray(prior, float) * np.exp(rationality * (reward - reward.max()))
    if safe.any():
        w = w * safe
    return w / w.sum()


def grid_egoism(traj: np.ndarray, start: np.ndarray, v0: float,
                cfg: PlannerConfig) -> np.ndarray:
    """``[C]``: the egoism of one driver's trajectories ``traj [C, T, 2]`` (steps of
    :data:`STEP_S`) read on the planner's grid (every ``cfg.dt``, ``cfg.horizon`` steps)
    from its present ``start [2]`` and speed ``v0``
    (:func:`planner.joint.modes.points_egoism`)."""
    every = round(cfg.dt / STEP_S)
    return points_egoism(traj[:, every - 1::every][:, :cfg.horizon], start, float(v0), cfg)


def game_select(modes: np.ndarray, prior: np.ndarray, present: tuple, scored: np.ndarray,
                cfg: PlannerConfig, k: int = 6) -> list[int]:
    """The ``k`` candidates that cover the game's law (module docstring); where fewer
    than ``k`` are safe, the unsafe ones of most prior fill the ``k``."""
    w = game_weights(modes, prior, present, cfg)
    dist = modes_distance(modes, scored)
    keep = np.flatnonzero(w > 0)
    chosen = [int(keep[i]) for i in greedy_cover(w[keep], dist[np.ix_(keep, keep)], k)]
    rest = [int(c) for c in np.argsort(-np.asarray(prior, float), kind="stable")
            if c not in chosen]
    return chosen + rest[:k - len(chosen)]


def game_repair(own: np.ndarray, modes: np.ndarray, prior: np.ndarray, present: tuple,
                cfg: PlannerConfig) -> np.ndarray:
    """``[J, N, T, 2]``: the joint modes ``own`` with each unsafe one replaced by the most
    weighted safe candidate of ``modes [C, N, T, 2]`` (weights :func:`game_weights` with
    ``prior [C]``) not yet used (module docstring)."""
    start, heading0, _, sizes = present
    bad = np.flatnonzero(unsafe(own, start, heading0, sizes, cfg))
    if len(bad) == 0:
        return own
    w = game_weights(modes, prior, present, cfg)
    safe = ~unsafe(modes, start, heading0, sizes, cfg)
    order = [int(c) for c in np.argsort(-w, kind="stable") if safe[c]]
    out = own.copy()
    for j, c in zip(bad, order):
        out[j] = modes[c]
    return out
