"""The predictor evaluated as a stream: online calibration in recording time.

Every evaluation window is a prediction made at its current frame ``t`` of recording
``sources[source]``; it is *resolved* at frame ``t + F``, when its last true point exists.
The stream visits the recordings in the order given (as a deployed predictor would drive
through them, one after the other) and inside each the frames in time order. At each
prediction the window takes the tracker's thresholds as they stand; a window's own score
reaches the tracker only at its resolution (resolutions at frame ``T`` come before the
predictions made at ``T``; a recording's pending windows all resolve before the next
recording starts). See :mod:`models.online_calibration` for the score and the update.

Also here: the *oracle* (the banded calibration of :mod:`models.calibration` fitted on
the evaluated windows themselves: hindsight, the bound on sharpness for a calibration of
that form), and the ellipses' mean area (``pi q sqrt(det Sigma)`` for the ellipse
``m2 <= q``, m^2, over windows and steps of the minADE mode).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data import metrics as M
from data.constants import FRAME_DT
from models import calibration
from models.online_calibration import LEVELS, PLANNER_LEVEL, QuantileTracker, TrackerConfig, \
    chi2_2


@dataclass(frozen=True)
class Stream:
    """The windows' scores and event keys: ``m2 [B, F]`` (squared Mahalanobis scores of
    the minADE mode under the base calibration), ``det [B, F]`` (its covariances'
    determinants, m^4), ``source [B]`` (recording rank), ``frame [B]`` (prediction frame)."""

    m2: np.ndarray
    det: np.ndarray
    source: np.ndarray
    frame: np.ndarray

    @property
    def steps(self) -> int:
        return self.m2.shape[1]


def minade_scores(modes: np.ndarray, covs: np.ndarray, gt: np.ndarray):
    """``(m2 [B, F], det [B, F])`` of the minADE mode: ``modes [B, K, F, 2]``, ``covs
    [B, K, F, 2, 2]``, ``gt [B, F, 2]``."""
    _, _, best = M.min_ade_fde(modes, gt)
    rows = np.arange(len(gt))
    return M.mahalanobis2(gt - modes[rows, best], covs[rows, best])


def stream_of(modes, covs, samples: dict, source: np.ndarray) -> Stream:
    """The :class:`Stream` of evaluation windows (``samples`` with ``fut`` and ``frame``)."""
    m2, det = minade_scores(modes, covs, samples["fut"].astype(np.float64))
    return Stream(m2, det, np.asarray(source, np.int64), np.asarray(samples["frame"], np.int64))


def run(stream: Stream, cfg: TrackerConfig = TrackerConfig()):
    """``(thresholds [B, L, F], tracker)``: each window's thresholds at its prediction time
    and the tracker after the whole stream."""
    tracker = QuantileTracker(stream.steps, cfg)
    n = len(stream.m2)
    resolve = stream.frame + stream.steps
    res_order = np.lexsort((resolve, stream.source))
    out = np.empty((n, len(cfg.levels), stream.steps))
    j = 0
    for i in np.lexsort((stream.frame, stream.source)):
        key = (stream.source[i], stream.frame[i])
        while j < n and (stream.source[res_order[j]], resolve[res_order[j]]) <= key:
            tracker.update(stream.m2[res_order[j]])
            j += 1
        out[i] = tracker.thresholds()
    return out, tracker


def warmed(stream: Stream, frame: int, cfg: TrackerConfig = TrackerConfig()) -> QuantileTracker:
    """The tracker after every window of one recording resolved by ``frame`` (resolution
    frame ``<= frame``), in resolution order: the state a predictor that had run since
    the recording began would have at ``frame``."""
    tracker = QuantileTracker(stream.steps, cfg)
    resolve = stream.frame + stream.steps
    for i in np.argsort(resolve, kind="stable"):
        if resolve[i] > frame:
            break
        tracker.update(stream.m2[i])
    return tracker


def online_covariance(covs: np.ndarray, thr: np.ndarray, levels=LEVELS) -> np.ndarray:
    """``[B, K, F, 2, 2]``: the base ``covs`` scaled per window and step by the planner
    level's tracked factor at the window's prediction time (``thr [B, L, F]``)."""
    i90 = list(levels).index(PLANNER_LEVEL)
    return covs * (thr[:, i90] / chi2_2(PLANNER_LEVEL))[:, None, :, None, None]


def offline_thresholds(stream: Stream, levels=LEVELS) -> np.ndarray:
    """``[B, L, F]``: the nominal chi2(2) thresholds of the base calibration."""
    q = chi2_2(np.asarray(levels))[None, :, None]
    return np.broadcast_to(q, (len(stream.m2), len(levels), stream.steps))


def coverage(stream: Stream, thr: np.ndarray, levels=LEVELS) -> dict:
    """``{"coverage": {L: share}, "coverage_by_step": {L: [F]}, "area90": m^2}`` of the
    ellipses ``m2 <= thr [B, L, F]``."""
    inside = stream.m2[:, None, :] <= thr
    i90 = list(levels).index(PLANNER_LEVEL)
    area = np.pi * thr[:, i90] * np.sqrt(stream.det)
    return {"coverage": {f"{lv:g}": float(inside[:, k].mean()) for k, lv in enumerate(levels)},
            "coverage_by_step": {f"{lv:g}": [float(v) for v in inside[:, k].mean(0)]
                                 for k, lv in enumerate(levels)},
            "area90": float(area.mean())}


def over_time(stream: Stream, thr: dict[str, np.ndarray], sources: tuple,
              dt: float = FRAME_DT, minute_s: float = 60.0) -> list[dict]:
    """Per recording and minute of it (by prediction time), the windows and the 90%
    coverage under each named thresholds ``[B, L, F]``: ``[{"file", "minute", "windows",
    name: share, ...}]`` in stream order."""
    i90 = list(LEVELS).index(PLANNER_LEVEL)
    minute = np.floor(stream.frame * dt / minute_s).astype(np.int64)
    rows = []
    for s in np.unique(stream.source):
        for m in np.unique(minute[stream.source == s]):
            sel = (stream.source == s) & (minute == m)
            row = {"file": int(sources[s][1]), "minute": int(m), "windows": int(sel.sum())}
            for name, t in thr.items():
                row[name] = float((stream.m2[sel] <= t[sel][:, i90]).mean())
            rows.append(row)
    return rows


def oracle_covariance(modes, aleatoric, epistemic, samples: dict) -> np.ndarray:
    """``[B, K, F, 2, 2]``: the banded calibration fitted on these very windows
    (hindsight: the sharpness bound, never a predictor's calibration)."""
    gt = samples["fut"].astype(np.float64)
    _, _, best = M.min_ade_fde(modes, gt)
    rows = np.arange(len(gt))
    speed = calibration.current_speed(samples)
    cal = calibration.fit(gt - modes[rows, best], aleatoric[rows, best],
                          epistemic[rows, best], speed, level=PLANNER_LEVEL)
    return cal.apply(aleatoric, epistemic, speed)


def plot_over_time(rows: list[dict], names=("offline", "online"), level: float = PLANNER_LEVEL,
                   ax=None, title: str = ""):
    """The 90% coverage per minute of recording, recordings one after the other (thin
    lines: a new recording), against the nominal level (dotted). Returns the axes."""
    from data.plotting import new_axes
    ax = new_axes(ax, (8, 4))
    x = np.arange(len(rows))
    for name in names:
        ax.plot(x, [r[name] for r in rows], marker=".", label=name)
    ax.axhline(level, color="k", linestyle=":", linewidth=1)
    for i in range(1, len(rows)):
        if rows[i]["file"] != rows[i - 1]["file"]:
            ax.axvline(i - 0.5, color="0.8", linewidth=0.8)
    ax.set_xlabel("minute of recording (recordings in stream order)")
    ax.set_ylabel(f"{level:.0%} coverage")
    ax.set_ylim(0, 1.02)
    ax.set_title(title or "coverage over time", fontsize=10)
    ax.legend(loc="lower right")
    return ax


OFFLINE = calibration.CALIBRATIONS  # as fitted (the online one's base), one scale, none
EVAL_CALIBRATIONS = OFFLINE + ("online", "oracle")


@dataclass(frozen=True)
class Calibrations:
    """Every calibration of one evaluation: ``table {name: {"coverage", "coverage_by_step",
    "area90"}}``, the base (banded) calibration's ``stream``, the online ``thresholds
    [B, L, F]``, the ``tracker`` after the stream and the chosen calibration's
    ``covariance [B, K, F, 2, 2]``."""

    table: dict
    stream: Stream
    thresholds: np.ndarray
    tracker: QuantileTracker
    covariance: np.ndarray


def calibrations(pred, modes, aleatoric, epistemic, samples: dict, source: np.ndarray,
                 chosen: str = "banded", cfg: TrackerConfig = TrackerConfig()) -> Calibrations:
    """Each calibration of ``EVAL_CALIBRATIONS`` scored on the same windows, each
    covariance computed once; ``pred`` (an :class:`models.predictor.EnsemblePredictor`)
    with its checkpoint's metadata; the online one tracks the banded one. ``modes [B, K,
    F, 2]``, parts ``[B, K, F, 2, 2]``."""
    if chosen not in EVAL_CALIBRATIONS:
        raise ValueError(f"calibration: one of {', '.join(EVAL_CALIBRATIONS)}")
    table, streams, kept = {}, {}, {}
    for name in OFFLINE + ("oracle",):
        covs = (oracle_covariance(modes, aleatoric, epistemic, samples) if name == "oracle"
                else pred.with_calibration(name).covariance(aleatoric, epistemic, samples))
        streams[name] = stream_of(modes, covs, samples, source)
        table[name] = coverage(streams[name], offline_thresholds(streams[name]))
        if name == chosen or (name == "banded" and chosen == "online"):
            kept[name] = covs
    base = streams["banded"]
    thr, tracker = run(base, cfg)
    table["online"] = coverage(base, thr)
    covs = online_covariance(kept["banded"], thr) if chosen == "online" else kept[chosen]
    return Calibrations(table, base, thr, tracker, covs)
