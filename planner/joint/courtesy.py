"""Each real driver's courtesy from the pair's own recent past (issue 28, item 1).

At a few past times ``t_0 - tau`` both drivers' marginal predictions (made from what
was recorded by then) and the game's law over their mode pairs at a candidate pair
``(gamma_L, gamma_F)`` (:func:`planner.joint.modes.game_joint`) predict what the two
did next; what they did is recorded by ``t_0``. So the posterior over the candidate
grid is

.. math::

    P(\\gamma_L, \\gamma_F \\mid \\text{past}) \\propto \\prod_{\\tau}
    \\sum_{i, j} p_{\\gamma}(i, j)\\, \\prod_{t \\le \\tau}
    \\mathcal{N}(x^L_t; \\mu^L_{i,t}, \\Sigma^L_{i,t})\\,
    \\mathcal{N}(x^F_t; \\mu^F_{j,t}, \\Sigma^F_{j,t}),

uniform prior; each driver's estimate is its posterior mean. Every input is known at
``t_0``: the law of the other driver is the game's joint law, the one the joint
prediction then uses.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from data.metrics import LOG_2PI, mahalanobis2
from data.prediction import Prediction

from ..game.config import PlannerConfig
from .modes import RATIONALITY, Present, game_joint

GAMMAS = (0.0, 0.25, 0.5, 0.75, 1.0)


class PastWindow(NamedTuple):
    """The pair at a past time, leader first: its marginals ``preds``, the pair then
    (:class:`~planner.joint.modes.Present`) and the recorded positions after it up to
    ``t_0``, ``seen [2, n, 2]`` (n >= 1 steps of the predictions' grid)."""

    preds: tuple[Prediction, Prediction]
    now: Present
    seen: np.ndarray


def _log_likelihood(w: PastWindow, gammas, cfg: PlannerConfig, rationality: float) -> float:
    """``log sum_ij p_gamma(i, j) N(seen | modes (i, j))`` over the seen steps."""
    jp = game_joint(*w.preds, w.now, cfg, gammas=gammas, rationality=rationality)
    n = w.seen.shape[1]
    m2, det = mahalanobis2(w.seen[None] - jp.modes[:, :, :n], jp.covs[:, :, :n])
    log_mode = np.log(np.maximum(jp.probs, 1e-300)) + (
        -0.5 * (m2 + np.log(det)) - LOG_2PI).sum((1, 2))
    top = log_mode.max()
    return float(top + np.log(np.exp(log_mode - top).sum()))


def courtesy_posterior(windows: list[PastWindow], cfg: PlannerConfig,
                       gammas=GAMMAS, rationality: float = RATIONALITY):
    """``(posterior [G, G] over (gamma_L, gamma_F), (estimate_L, estimate_F))``; with no
    window, the uniform prior (estimates at the grid's mean)."""
    g = np.asarray(gammas, dtype=float)
    log_p = np.zeros((len(g), len(g)))
    for w in windows:
        for a, gl in enumerate(g):
            for b, gf in enumerate(g):
                log_p[a, b] += _log_likelihood(w, (gl, gf), cfg, rationality)
    post = np.exp(log_p - log_p.max())
    post /= post.sum()
    return post, (float(post.sum(1) @ g), float(post.sum(0) @ g))
