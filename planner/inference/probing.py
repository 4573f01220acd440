"""The probe: one small search of the opponent's game that a learned law reads.

A law (:class:`planner.inference.OpponentLaw`) may read, besides the game's features,
one small search of the opponent's game at :data:`PROBE_GAMMA` whatever the belief (its
``probe_iterations``; the loop runs it and appends its first move's statistics per
action, :data:`PROBE_STATS`, to the features). The opponent's searched
reward is linear in its gamma, ``R_j(gamma) = gamma E_O,j + (1 - gamma) E_E,j``, so the
one probe gives every candidate's values; :func:`gamma_inputs` reads each candidate's
advantage and expected rank per action from it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..game.config import PlannerConfig
from ..game.game import Agent
from ..game.ranges import Ranges
from ..search.extraction import ActionStats
from .inference import expected_ranks
from .law import N_FEATURES, N_PROBE_ACTIONS, first_move

# the probe: one small search of the opponent's game at a fixed gamma, per action j of its
# first move (action-major in the features, after FEATURES): these statistics
PROBE_GAMMA = 0.5
PROBE_STATS = ("available", "share", "opp", "ego", "opp_se", "ego_se")
N_PROBE = len(PROBE_STATS) * N_PROBE_ACTIONS
# per candidate gamma and action, read from the probe (:func:`gamma_inputs`)
GAMMA_INPUTS = ("advantage", "rank")


def probe(e: Agent, o: Agent, cfg: PlannerConfig, ranges: Ranges | None, iterations: int,
          seed: int, obstacles=None, t_root: float = 0.0) -> ActionStats:
    """The probe: one search of the opponent's game at :data:`PROBE_GAMMA` (whatever
    the opponent's gamma, so that it never depends on a belief) with ``iterations``;
    the :class:`~planner.search.ActionStats` of its first move."""
    return first_move(e, replace(o, gamma=PROBE_GAMMA), cfg, ranges, iterations, seed,
                      obstacles, t_root)[1]


def probe_block(stats: ActionStats) -> np.ndarray:
    """``[N_PROBE]``: per action of the default set (action-major) :data:`PROBE_STATS`:
    1 where the probe tried it safely (else 0 and its statistics 0), its share of the
    first move's visits, the mean normalised egoisms of opponent and ego and their
    errors (the larger of the standard and split-half errors)."""
    a = N_PROBE_ACTIONS
    vis = np.nan_to_num(stats.visits[:a])
    ok = np.isfinite(stats.opp[:a]) & np.isfinite(stats.ego[:a]) & (vis > 0)
    share = vis / max(float(vis.sum()), 1.0)
    cols = np.stack([ok.astype(float), share, stats.opp[:a], stats.ego[:a],
                     stats.opp_noise[:a], stats.ego_noise[:a]], 1)
    return np.where(ok[:, None], np.nan_to_num(cols), 0.0).ravel()


def gamma_inputs(features: np.ndarray, gammas: np.ndarray) -> np.ndarray:
    """``[M, A, 2]``-flattened ``[M, 2 A]``: per candidate ``gammas [M]`` and action
    ``j`` (action-major) :data:`GAMMA_INPUTS`, read from the probe block at the end of
    ``features [F]`` (or one row per candidate, ``[M, F]``): the advantage ``R_j(gamma)
    - max_k R_k(gamma)`` of ``R_j = gamma E_O,j + (1 - gamma) E_E,j`` (the probe's mean
    egoisms; R is linear in gamma, so one probe gives every candidate's values) in units
    of 0.05, clipped to [-8, 0], and the expected rank of ``j`` under the values' noise
    (:func:`planner.inference.inference.expected_ranks`, 0 best); an action the probe
    did not try safely: advantage -8, rank ``A - 1``."""
    f = np.asarray(features, dtype=float)
    g = np.asarray(gammas, dtype=float)
    blk = f[..., N_FEATURES:N_FEATURES + N_PROBE].reshape(*f.shape[:-1], N_PROBE_ACTIONS,
                                                         len(PROBE_STATS))
    blk = np.broadcast_to(blk, (len(g), N_PROBE_ACTIONS, len(PROBE_STATS)))
    ok = blk[..., 0] > 0
    w = g[:, None]
    r = np.where(ok, w * blk[..., 2] + (1 - w) * blk[..., 3], np.nan)
    se = np.sqrt((w * blk[..., 4]) ** 2 + ((1 - w) * blk[..., 5]) ** 2)
    top = np.max(np.where(ok, r, -np.inf), axis=1, keepdims=True)
    adv = np.where(ok & np.isfinite(top), np.clip((r - top) / 0.05, -8.0, 0.0), -8.0)
    rank = np.where(ok, np.nan_to_num(expected_ranks(r, se)), N_PROBE_ACTIONS - 1.0)
    return np.stack([adv, rank], 2).reshape(len(g), -1)
