"""What the ego believes of the opponent's gamma in a closed loop (issue 44): inferred
online (Algorithm 3), the truth (an oracle), or one value held throughout.

* ``infer``: the posterior of :class:`planner.inference.GammaEstimator`, updated from
  every observed opponent action (the paper's loop);
* ``oracle``: the opponent's true gamma from the start, no inference (the bound a
  belief could reach: Sunberg et al.'s omniscient planner);
* ``fixed``: one gamma throughout, no inference: the prior's mean by default (0.5 on the
  uniform grid), or a chosen candidate (the best fixed gamma in hindsight is a bound
  over such runs).

The two non-inferring beliefs cost no search: the loop skips the inference step.
"""

from __future__ import annotations

import numpy as np

from .inference import GammaEstimator, InferenceConfig

BELIEFS = ("infer", "oracle", "fixed")


class FixedBelief:
    """A belief that never moves: ``estimate`` is ``gamma`` at every step; ``observe``
    takes the loop's observations and changes nothing (weight 0). The loop runs no
    inference search for it, so it needs none of the estimator's other parts."""

    def __init__(self, gamma: float) -> None:
        if not 0 <= gamma <= 1:
            raise ValueError(f"a held belief must be in [0, 1], got {gamma}")
        self.estimate = float(gamma)

    def observe(self, decision, v_then: float, v_now: float, span: float, vmax: float,
                actions) -> float:
        return 0.0


def prior_mean(cfg: InferenceConfig) -> float:
    """The mean gamma of ``cfg``'s prior over its candidates (0.5 for the default
    uniform grid)."""
    c = np.asarray(cfg.candidates, dtype=float)
    w = np.ones(len(c)) if cfg.prior is None else np.asarray(cfg.prior, dtype=float)
    return float(w @ c / w.sum())


def belief(mode: str, cfg: InferenceConfig, truth: float, held: float | None = None):
    """The ego's belief about one opponent of true gamma ``truth`` in ``mode``
    (:data:`BELIEFS`); ``held``: the ``fixed`` mode's gamma (None: the prior's mean)."""
    if mode == "infer":
        return GammaEstimator(cfg)
    if mode == "oracle":
        return FixedBelief(truth)
    if mode == "fixed":
        return FixedBelief(prior_mean(cfg) if held is None else held)
    raise ValueError(f"belief must be one of {', '.join(BELIEFS)}, got {mode!r}")
