"""The planner as a joint predictor of real drivers (``phmcts evaluate-joint``'s joint
metrics, issue 28): both drivers' learned marginals at the pair's start frame, the
product of marginals (its six most probable joint modes) against the game's joint modes
(:func:`planner.joint.game_joint`), scored on the recorded futures of both by
:mod:`data.joint_metrics`.

Nothing after the start frame decides an input: the roles (who leads the game) are the
start-frame rule's (:mod:`data.rules`), the predictions read the recorded past only, and
the recorded futures are only scored against.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from data.joint_metrics import JOINT_K, JointPrediction, joint_scores
from data.prediction import Prediction

from . import adapters


class PairWindow(NamedTuple):
    """Both drivers of a scene at its start frame, leader first: ``preds`` (their
    learned marginals), ``gt [2, T, 2]`` (the recorded futures, scored only),
    ``final_heading``/``final_speed [2]`` (the truth's, for the miss thresholds) and
    the pair then (:class:`planner.joint.Present`)."""

    preds: tuple[Prediction, Prediction]
    gt: np.ndarray
    final_heading: np.ndarray
    final_speed: np.ndarray
    now: object


METHODS = ("marginal", "game", "game_gamma05", "cover_only")
NOISY_GT_STEPS = 30  # the noisy ground truth's horizon: the predictor's 3 s
PAST_LAGS = (5, 10)  # the past times the courtesies are read from: frames before t_0


def _present(scene, lag: int = 0):
    """The pair ``lag`` frames before its start frame, leader first
    (:class:`planner.joint.Present`): the recorded positions and headings, and the
    speeds along the reference paths (the game's agents' ``v0``)."""
    from planner.joint.modes import Present
    agents = (scene.ego, scene.opponent)
    idx = [a.start - lag for a in agents]
    return Present(np.stack([a.track.xy[i] for a, i in zip(agents, idx)]),
                   np.array([a.track.psi[i] for a, i in zip(agents, idx)]),
                   np.array([a.v[i] for a, i in zip(agents, idx)]),
                   tuple((a.length, a.width) for a in agents))


def pair_window(fd, scene, checkpoint=None, rng: np.random.Generator | None = None
                ) -> PairWindow | None:
    """The scene's :class:`PairWindow` (None when a driver's recording ends before the
    predictor's horizon); with ``rng``, the marginals are the noisy ground truth instead
    (the paper's heuristic ablation: six copies of each recorded future, N(0, 0.4^2) m
    per point, :meth:`data.prediction.Prediction.from_ground_truth`)."""
    p = scene.pair
    agents = (scene.ego, scene.opponent)
    if any(len(a.future) < NOISY_GT_STEPS for a in agents):
        return None
    preds = _learned(fd, scene, p.frame, checkpoint) if rng is None else tuple(
        Prediction.from_ground_truth(a.future[:NOISY_GT_STEPS], scene.dt,
                                     p.frame * scene.dt, i, rng)
        for i, a in zip((p.ego_id, p.opponent_id), agents))
    steps = preds[0].steps
    if any(len(a.future) < steps for a in agents):
        return None
    ends = [a.start + steps for a in agents]
    return PairWindow(
        preds, np.stack([a.future[:steps] for a in agents]),
        np.array([a.track.psi[e] for a, e in zip(agents, ends)]),
        np.array([np.hypot(*a.track.vxy[e]) for a, e in zip(agents, ends)]),
        _present(scene))


def _learned(fd, scene, frame: int, checkpoint=None) -> tuple[Prediction, Prediction]:
    """Both drivers' learned marginals at ``frame`` from what was recorded by then."""
    from models.features import samples_at
    pred = adapters.predictor_for(str(checkpoint or adapters.DEFAULT_CHECKPOINT),
                                  fd.road_map)
    p = scene.pair
    ids = [p.ego_id, p.opponent_id]
    samples = samples_at(fd.tracks, ids, frame, pred.bank, pred.cfg.features, p.case_id)
    return tuple(pred.predict(samples, ids, [frame * scene.dt] * 2))


def past_windows(fd, scene, checkpoint=None, lags=PAST_LAGS) -> list:
    """:class:`planner.joint.courtesy.PastWindow` of the pair ``lags`` frames before
    its start frame (where both were recorded then): their marginals from the record up
    to that frame, and their recorded positions from it to the start frame."""
    from planner.joint.courtesy import PastWindow
    agents = (scene.ego, scene.opponent)
    out = []
    for lag in lags:
        if any(a.start < lag for a in agents):
            continue
        seen = np.stack([a.track.xy[a.start - lag + 1:a.start + 1] for a in agents])
        out.append(PastWindow(_learned(fd, scene, scene.pair.frame - lag, checkpoint),
                              _present(scene, lag), seen))
    return out


def courtesies(fd, scene, checkpoint=None) -> tuple[float, float]:
    """Both drivers' courtesy estimates ``(gamma_L, gamma_F)`` from the pair's past
    (:func:`planner.joint.courtesy.courtesy_posterior`)."""
    from planner.game.config import PlannerConfig
    from planner.joint.courtesy import courtesy_posterior
    return courtesy_posterior(past_windows(fd, scene, checkpoint), PlannerConfig())[1]


def joint_of(w: PairWindow, method: str, gammas=(0.5, 0.5), k: int = JOINT_K
             ) -> JointPrediction:
    """A joint prediction of the window: ``marginal`` (the product of marginals; scored
    by its ``k`` most probable modes), ``game`` (:func:`planner.joint.joint_modes` at the
    courtesies ``gammas``), the ablations ``game_gamma05`` (the game at 0.5 for both)
    and ``cover_only`` (the product of marginals, the ``k`` modes that cover it: the
    game's selection without the game)."""
    from planner.game.config import PlannerConfig
    from planner.joint.modes import cover, joint_modes
    if method == "game_gamma05":
        method, gammas = "game", (0.5, 0.5)
    if method == "game":
        return joint_modes(*w.preds, w.now, PlannerConfig(), gammas=gammas, k=k)
    product = JointPrediction.from_marginals(list(w.preds))
    return cover(product, k) if method == "cover_only" else product


def scores(w: PairWindow, jp: JointPrediction, k: int = JOINT_K) -> dict:
    """:func:`data.joint_metrics.joint_scores` of one window."""
    return joint_scores(jp, w.gt, w.final_heading, w.final_speed, w.now.start,
                        w.now.heading0, w.now.sizes, k)
