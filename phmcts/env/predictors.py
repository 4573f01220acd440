"""Any predictor in the loop (issue 46): a user's marginal predictor as the PH-MCTS
driver's heuristic, and the constant-velocity one as the first row beside it.

The contract is one call, ``predictor(xy, t_now, who) -> Prediction``:

* ``xy [T, 2]``: the car's positions (world metres) every 0.1 s up to now, the
  recording before the episode's start (its history at the start frame, 1 s) followed
  by the episode's own steps, the present last;
* ``t_now``: the present (s, the recording's clock);
* ``who``: 0 the controlled car, 1 the other;
* it returns a :class:`data.prediction.Prediction` of that car from ``t_now`` (K modes,
  probabilities, covariances, its own ``dt``; the planner resamples it to its 5 steps
  of 0.5 s, so it must cover 2.5 s).

:func:`as_heuristic` wraps it as the loop's :class:`planner.loop.LoopHeuristic`
(``learned``: the kind that reads a predictor); the shipped ensemble and noisy ground
truth are the environment's ``heuristic="learned"`` and ``"noisy-gt"``.
"""

from __future__ import annotations

import numpy as np

from data.constants import FRAME_DT
from data.prediction import Prediction

HORIZON_S = 3.0


def constant_velocity(xy: np.ndarray, t_now: float, who: int) -> Prediction:
    """One mode at the last step's velocity for 3 s at 0.1 s, its spread growing
    ``0.3 + 0.5 t`` m (a baseline, not tuned)."""
    xy = np.asarray(xy, dtype=float)
    vel = (xy[-1] - xy[-2]) / FRAME_DT if len(xy) > 1 else np.zeros(2)
    t = FRAME_DT * np.arange(1, int(round(HORIZON_S / FRAME_DT)) + 1)
    modes = (xy[-1] + t[:, None] * vel)[None]
    sd = 0.3 + 0.5 * t
    covs = (sd ** 2)[None, :, None, None] * np.eye(2)
    return Prediction(modes, np.ones(1), covs, FRAME_DT, t_now, who)


def as_heuristic(predictor, scene):
    """The loop's heuristic whose predictions are ``predictor``'s (module docstring) on
    the scene's recorded history and the loop's states."""
    from planner.loop.closed_loop import LoopHeuristic
    past = (np.asarray(scene.ego.history)[:-1], np.asarray(scene.opponent.history)[:-1])
    t_start = scene.pair.frame * FRAME_DT

    def predict(who: int, rec: dict) -> Prediction:
        own = np.asarray([p[who] for p in rec["xy"]], dtype=float)
        pred = predictor(np.concatenate([past[who], own]), t_start + rec["t"][-1], who)
        if not isinstance(pred, Prediction):
            raise TypeError(f"the predictor returned {type(pred).__name__}, not a "
                            "data.prediction.Prediction")
        return pred
    return LoopHeuristic("learned", predict)
