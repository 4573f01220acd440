"""The closed loop's online calibration (``--calibration online``): one
:class:`models.online_calibration.QuantileTracker` per loop, shared by the learned
heuristic and the predicted traffic, fed by the recorded traffic's resolved predictions.

* **Warm start, without hindsight.** At the loop's start frame ``t_s`` the tracker is in
  the state a predictor that had run since the recording began would have: the file's
  evaluation windows (every :data:`training.evaluate.EVAL_STRIDE` frames of every
  vehicle) whose truth had fully resolved by ``t_s`` (current frame ``+ F <= t_s``),
  in resolution order (:func:`training.stream.warmed`). Nothing after ``t_s`` enters.
* **In the loop.** Each traffic prediction made at frame ``t`` is held with its offline
  covariances; at the first traffic refresh at or after ``t + F`` it is scored against
  the vehicle's recorded positions (the world replays them, so they are the truth) and
  fed to the tracker; a vehicle whose track ends before ``t + F`` is never scored. The
  planned cars' own futures are simulated, not recorded: they never feed it. With
  ``--traffic none`` the warm start's state holds through the loop.
* **What changes.** Every prediction the planners receive (the learned heuristic's of
  the other planned car, the traffic's) has its covariances scaled per step by the
  tracker's 90% factor (:meth:`QuantileTracker.factors`) at the time it is made.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from data.prediction import Prediction

_STREAMS: dict = {}


def file_stream(fd, checkpoint: str):
    """The :class:`training.stream.Stream` of a file's evaluation windows under the
    checkpoint's offline calibration, computed once per (checkpoint, file) in a process."""
    key = (checkpoint, fd.scenario, fd.file, id(fd.tracks))
    if key not in _STREAMS:
        from models.features import windows
        from training.evaluate import EVAL_STRIDE
        from training.stream import Stream, stream_of

        from .adapters import predictor_for
        pred = predictor_for(checkpoint, fd.road_map)
        s = windows(fd.tracks, pred.bank, pred.cfg.features, EVAL_STRIDE)
        if len(s["origin"]) == 0:  # no vehicle recorded long enough: nothing to warm on
            f = pred.cfg.features.future
            _STREAMS[key] = Stream(np.zeros((0, f)), np.zeros((0, f)), np.zeros(0, np.int64),
                                   np.zeros(0, np.int64))
        else:
            modes, _, covs = pred.predict_arrays(s)
            _STREAMS[key] = stream_of(modes, covs, s, np.zeros(len(modes), np.int64))
    return _STREAMS[key]


class LoopCalibration:
    """The loop's tracker and the traffic predictions waiting for their truth."""

    def __init__(self, tracker, table, case_id=None) -> None:
        self.tracker = tracker
        self.warm_updates = tracker.updates
        self.table, self.case_id = table, case_id  # the recording: the traffic's truth
        self.pending: list[tuple[int, Prediction]] = []

    def scaled(self, p: Prediction) -> Prediction:
        """``p`` with its covariances ``[K, F, 2, 2]`` scaled by the current factors."""
        f = self.tracker.factors()[:p.steps]
        return replace(p, covs=p.covs * f[None, :, None, None])

    def feed(self, frame: int, preds: list[Prediction]) -> None:
        """Scores the held predictions resolved by ``frame``, then holds ``preds`` (made
        at ``frame``, offline covariances)."""
        from training.stream import minade_scores
        keep = []
        for made, p in self.pending:
            if made + p.steps > frame:
                keep.append((made, p))
                continue
            track = self.table.by_id(p.agent_id, self.case_id)
            frames = np.arange(made + 1, made + p.steps + 1)
            if frames[-1] > track.last_frame:
                continue  # left the recording before its truth was complete
            truth = track.xy[[track.index(int(f)) for f in frames]]
            m2, _ = minade_scores(p.modes[None], p.covs[None], truth[None])
            self.tracker.update(m2[0])
        self.pending = keep + [(frame, p) for p in preds]

    def summary(self) -> dict:
        """The tracker's updates before and during the loop and its final 90% factors."""
        f = self.tracker.factors()
        return {"kind": "online", "warm_updates": self.warm_updates,
                "loop_updates": self.tracker.updates - self.warm_updates,
                "factor90_mean": round(float(f.mean()), 4),
                "factor90_last": round(float(f[-1]), 4)}


def loop_calibration(kind: str, fd, frame: int, case_id=None, checkpoint=None):
    """The :class:`LoopCalibration` of a loop starting at ``frame`` of ``fd`` (of case
    ``case_id``; ``kind`` ``banded``: None, the offline calibration alone)."""
    if kind == "banded":
        return None
    if kind != "online":
        raise ValueError(f"calibration: banded or online, not {kind!r}")
    from training.stream import warmed

    from .adapters import DEFAULT_CHECKPOINT
    return LoopCalibration(warmed(file_stream(fd, str(checkpoint or DEFAULT_CHECKPOINT)),
                                  frame), fd.tracks, case_id)


def calibrated_traffic(predict, cal: LoopCalibration | None):
    """``predict(frame) -> [Prediction]`` of :func:`adapters.traffic_predictor`, fed to
    ``cal`` and scaled by it (``cal`` None: ``predict`` itself)."""
    if cal is None:
        return predict

    def wrapped(frame: int):
        preds = predict(frame)
        cal.feed(frame, preds)
        return [cal.scaled(p) for p in preds]
    return wrapped


def summary(cal: LoopCalibration | None) -> dict:
    """The loop's ``calibration`` record (``{"kind": "banded"}`` without one)."""
    return cal.summary() if cal is not None else {"kind": "banded"}


def calibrated(heuristic, cal: LoopCalibration | None):
    """A :class:`planner.loop.LoopHeuristic` whose learned predictions ``cal`` scales
    (others, and ``cal`` None: itself)."""
    if cal is None or heuristic.predict is None:
        return heuristic
    predict = heuristic.predict
    return replace(heuristic, predict=lambda who, rec: cal.scaled(predict(who, rec)))
