"""The one place where the learned predictor meets the planner: the default checkpoint,
the ensemble loaded once per (checkpoint, map) in a process, its one-shot prediction of
a scene's opponent, and the closed loop's heuristic callback (``learned | noisy-gt |
none``, :class:`planner.loop.LoopHeuristic`). The commands import this; they do
not import each other for it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from data.constants import FRAME_DT

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "checkpoints" / "ensemble_ft_ma.pt"

# The learned joint predictor and it taught the game (each agent's readings and the unsafe
# mode pairs between agents): three heads each, seeds 0, 1, 2, trained on the ensemble's
# two layouts and on EP0, which the ensemble never saw, so that the heads learned what to
# make of marginals that err as they do on a new layout (JOINT_CARD.md). The heads of the
# ensemble's two layouts alone are `joint_ft_ma*.pt`, `joint_pairs_ft_ma*.pt`.
SEEDS = ("", "_s1", "_s2")
DEFAULT_JOINT = tuple(DEFAULT_CHECKPOINT.parent / f"joint_ft_ma_ep0{s}.pt" for s in SEEDS)
DEFAULT_GAME_JOINT = tuple(DEFAULT_CHECKPOINT.parent / f"joint_pairs_ft_ma_ep0{s}.pt"
                           for s in SEEDS)
DEFAULT_LAW = DEFAULT_CHECKPOINT.parent / "law_multi.pt"  # FT, MA and six synthetic layouts

_PREDICTORS: dict = {}
_LAWS: dict = {}


def opponent_law(checkpoint=None):
    """The learned :class:`planner.inference.OpponentLaw` (:class:`models.law_net.LearnedLaw`)
    of ``checkpoint`` (default: the shipped one), loaded once per process, on one thread;
    a law that reads a probe search gets its per-candidate inputs from
    :func:`planner.inference.gamma_inputs`."""
    import torch

    from models.law_net import LearnedLaw, load_law
    from planner.inference.probing import gamma_inputs
    key = str(checkpoint or DEFAULT_LAW)
    if key not in _LAWS:
        torch.set_num_threads(1)
        parts = load_law(key)
        _LAWS[key] = LearnedLaw(*parts, derive=gamma_inputs if parts[0].per_action else None)
    return _LAWS[key]


def predictor_for(checkpoint: str, road_map):
    """The ensemble bound to ``road_map``, loaded once per (checkpoint, map) in a process."""
    from models.predictor import EnsemblePredictor
    key = (checkpoint, id(road_map))
    if key not in _PREDICTORS:
        _PREDICTORS[key] = (EnsemblePredictor.load(checkpoint, road_map), road_map)
    return _PREDICTORS[key][0]


def learned_prediction(fd, scene, checkpoint=None):
    """The ensemble's :class:`~data.prediction.Prediction` of the scene's opponent at its
    start frame (one-shot: ``plan``, the search experiments, the demo)."""
    from models.features import sample_at
    pred = predictor_for(str(checkpoint or DEFAULT_CHECKPOINT), fd.road_map)
    sample = sample_at(fd.tracks, scene.pair.opponent_id, scene.pair.frame, pred.bank,
                       pred.cfg.features, scene.pair.case_id)
    return pred.predict(sample, [scene.pair.opponent_id], [scene.pair.frame * scene.dt])[0]


def _states(track, frame: int, h: int) -> np.ndarray:
    i = track.index(frame)
    a = max(0, i - h + 1)
    return np.concatenate([track.xy[a:i + 1], track.vxy[a:i + 1]], axis=1)


def _history(rec, a: int, recorded: np.ndarray, h: int):
    """``(states [<= h, 4], heading)``: agent ``a``'s recorded states before the start
    followed by its simulated ones from a loop's record ``rec``, the last ``h``."""
    xy = np.asarray(rec["xy"])[:, a]
    head = np.asarray(rec["heading"])[:, a]
    v = np.asarray(rec["v"])[:, a]
    sim = np.concatenate([xy, (v * np.cos(head))[:, None], (v * np.sin(head))[:, None]], 1)
    return np.concatenate([recorded, sim])[-h:], float(head[-1])


def loop_heuristic(kind: str, fd, scene, checkpoint=None, traffic: str = "none",
                   duration_s: float = 8.0):
    """The :class:`planner.loop.LoopHeuristic` of ``kind`` (``learned | noisy-gt |
    none``) for a scene, the learned predictor wired in for ``learned``; with ``traffic``
    other than ``none`` the learned predictor also sees the replayed vehicles' recorded
    histories as neighbours (over a loop of ``duration_s``)."""
    from planner.loop.closed_loop import LoopHeuristic
    if kind != "learned":
        return LoopHeuristic(kind)
    neighbours = ()
    if traffic != "none":
        from data.traffic import traffic_tracks
        p = scene.pair
        neighbours = traffic_tracks(fd.tracks, (p.ego_id, p.opponent_id), p.frame,
                                    int(np.ceil(duration_s / FRAME_DT)), p.case_id)
    return LoopHeuristic("learned", learned_heuristic(fd, scene, checkpoint, neighbours))


def learned_heuristic(fd, scene, checkpoint, neighbours=()):
    """``predict(who, rec)`` (a :class:`planner.loop.closed_loop.Predictor`): the ensemble on
    the recorded history before the start frame followed by the simulated states, the
    other planned car and the ``neighbours`` tracks present at the loop's frame (their
    recorded histories: the world replays them) as its neighbours."""
    import torch

    from models.features import sample_from_history

    torch.set_num_threads(1)  # one agent at a time: threads only add overhead (and the
    # planner's real-time targets are for one core)
    pred = predictor_for(str(checkpoint or DEFAULT_CHECKPOINT), fd.road_map)
    h = pred.cfg.features.history
    tracks = (scene.ego.track, scene.opponent.track)
    recorded = [_states(t, scene.pair.frame, h)[:-1] for t in tracks]
    ids = (scene.pair.ego_id, scene.pair.opponent_id)

    def history(rec, a):
        return _history(rec, a, recorded[a], h)

    def predict(who, rec):
        target, heading = history(rec, who)
        other, _ = history(rec, 1 - who)
        frame = scene.pair.frame + int(round(rec["t"][-1] / FRAME_DT))
        others = [other] + [_states(t, frame, h) for t in neighbours
                            if t.first_frame <= frame <= t.last_frame]
        sample = sample_from_history(target, heading, others, pred.bank, pred.cfg.features)
        t_now = scene.pair.frame * FRAME_DT + rec["t"][-1]
        return pred.predict(sample, [ids[who]], [t_now])[0]

    return predict


def traffic_predictor(fd, tracks, case_id=None, checkpoint=None):
    """``predict(frame) -> [Prediction]``: the ensemble on the recorded history (and
    recorded neighbours) of every one of ``tracks`` (a scene's traffic, of case
    ``case_id``) present at ``frame``, in one batch; the ensemble and the frame index
    are loaded at the first frame with a vehicle present, once."""
    from data.traffic import present
    loaded = {}

    def predict(frame: int):
        here = present(tracks, frame)
        if not here:
            return []
        if not loaded:
            import torch

            from models.features import frame_index
            torch.set_num_threads(1)
            loaded["pred"] = predictor_for(str(checkpoint or DEFAULT_CHECKPOINT), fd.road_map)
            loaded["index"] = frame_index(fd.tracks)
        from models.features import samples_at
        pred, ids = loaded["pred"], [t.track_id for t in here]
        samples = samples_at(fd.tracks, ids, frame, pred.bank, pred.cfg.features, case_id,
                             loaded["index"])
        return pred.predict(samples, ids, [frame * FRAME_DT] * len(ids))

    return predict


def learned_group_heuristic(fd, gs, checkpoint=None):
    """``predict(who, rec)`` for a group's loop (:class:`planner.loop.skeleton.
    LoopHeuristic`): the ensemble on member ``who``'s recorded history before the start
    frame followed by its simulated states, the other members as its neighbours."""
    import torch

    from models.features import sample_from_history

    torch.set_num_threads(1)
    pred = predictor_for(str(checkpoint or DEFAULT_CHECKPOINT), fd.road_map)
    h = pred.cfg.features.history
    recorded = [_states(a.track, gs.group.frame, h)[:-1] for a in gs.agents]

    def history(rec, a):
        return _history(rec, a, recorded[a], h)

    def predict(who, rec):
        target, heading = history(rec, who)
        others = [history(rec, a)[0] for a in range(len(gs.agents)) if a != who]
        sample = sample_from_history(target, heading, others, pred.bank, pred.cfg.features)
        t_now = gs.group.frame * FRAME_DT + rec["t"][-1]
        return pred.predict(sample, [gs.agents[who].track.track_id], [t_now])[0]

    return predict
