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
from .modes import RATIONALITY, Present, game_law, mode_scores

GAMMAS = (0.0, 0.25, 0.5, 0.75, 1.0)


class PastWindow(NamedTuple):
    """The pair at a past time, leader first: its marginals ``preds``, the pair then
    (:class:`~planner.joint.modes.Present`) and the recorded positions after it up to
    ``t_0``, ``seen [2, n, 2]`` (n >= 1 steps of the predictions' grid)."""

    preds: tuple[Prediction, Prediction]
    now: Present
    seen: np.ndarray


def _seen_log_density(jp, seen: np.ndarray) -> np.ndarray:
    """``[J]``: each joint mode's log density of the recorded ``seen [2, n, 2]`` over its
    first ``n`` steps."""
    n = seen.shape[1]
    m2, det = mahalanobis2(seen[None] - jp.modes[:, :, :n], jp.covs[:, :, :n])
    return (-0.5 * (m2 + np.log(det)) - LOG_2PI).sum((1, 2))


def courtesy_posterior(windows: list[PastWindow], cfg: PlannerConfig,
                       gammas=GAMMAS, rationality: float = RATIONALITY):
    """``(posterior [G, G] over (gamma_L, gamma_F), (estimate_L, estimate_F))``; with no
    window, the uniform prior (estimates at the grid's mean)."""
    g = np.asarray(gammas, dtype=float)
    log_p = np.zeros((len(g), len(g)))
    for w in windows:  # the mode pairs' scores and densities once, the law per candidate
        scores = mode_scores(*w.preds, w.now, cfg)
        log_n = _seen_log_density(scores.prior, w.seen)
        for a, gl in enumerate(g):
            for b, gf in enumerate(g):
                law = game_law(scores, (gl, gf), rationality)
                law = law / law.sum()  # as a JointPrediction holds it
                log_mode = np.log(np.maximum(law, 1e-300)) + log_n
                top = log_mode.max()
                log_p[a, b] += float(top + np.log(np.exp(log_mode - top).sum()))
    post = np.exp(log_p - log_p.max())
    post /= post.sum()
    return post, (float(post.sum(1) @ g), float(post.sum(0) @ g))
