"""The recorded traffic around a pair, and the obstacle contract the planner checks.

An :class:`Obstacle` is one non-reactive vehicle's future as a planner sees it (numpy
only): ``xy [T, 2]`` world positions and ``heading [T]`` at ``t0 + dt * (0..T-1)`` (index
0 is the present), ``valid [T]`` (False where the vehicle is not there: before it enters
or after it leaves the recording), the box size, the vehicle's id and ``prob``, the
probability of this future (a predicted mode's; 1 for the recorded one).

Where obstacles come from (``TRAFFIC_SOURCES``, the ``--traffic`` vocabulary):

* ``log``: the recorded future (:func:`log_obstacles`), an oracle for comparison;
* ``predicted``: what a planner may honestly know, a predictor's modes from each
  vehicle's history (:func:`obstacles_from_prediction`; the composition root runs the
  predictor). Only vehicles present at the planning time have a history to predict
  from; a vehicle that enters the recording later is unknown to the planner;
* ``none``: the two-car world.

The traffic of a scene (:func:`traffic_tracks`) is every other vehicle of the same file
(and case) recorded at some frame of ``[frame, frame + frames]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constants import FRAME_DT
from .errors import DataError
from .prediction import Prediction
from .tracks import Track, TrackTable

TRAFFIC_SOURCES = ("predicted", "log", "none")
MIN_MODE_PROB = 0.1  # predicted modes less likely than this are not checked
MAX_MODES = 3  # at most this many predicted modes a vehicle (the most likely)
STILL_M = 0.05  # a step shorter than this keeps the previous heading


@dataclass(frozen=True)
class Obstacle:
    xy: np.ndarray
    heading: np.ndarray
    valid: np.ndarray
    length: float
    width: float
    dt: float
    t0: float
    vehicle_id: int
    prob: float = 1.0

    def __post_init__(self) -> None:
        xy = np.asarray(self.xy, dtype=np.float64)
        heading = np.asarray(self.heading, dtype=np.float64)
        valid = np.asarray(self.valid, dtype=bool)
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 1:
            raise DataError(f"Obstacle.xy must be [T, 2], got {xy.shape}")
        if heading.shape != (len(xy),) or valid.shape != (len(xy),):
            raise DataError("Obstacle.heading and valid must be [T] like xy")
        if not (np.all(np.isfinite(xy[valid])) and np.all(np.isfinite(heading[valid]))):
            raise DataError("Obstacle positions and headings must be finite where valid")
        if not (self.length > 0 and self.width > 0 and self.dt > 0 and 0 < self.prob <= 1):
            raise DataError("Obstacle: length, width, dt > 0 and 0 < prob <= 1 required")
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "heading", heading)
        object.__setattr__(self, "valid", valid)

    @property
    def times(self) -> np.ndarray:
        return self.t0 + self.dt * np.arange(len(self.xy))

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(xy [n, 2], heading [n], valid [n])`` at times ``t [n]``: linear in position,
        the nearest earlier sample's heading, valid where both neighbouring samples are."""
        t = np.asarray(t, dtype=np.float64)
        f = (t - self.t0) / self.dt
        i = np.clip(np.floor(f + 1e-9).astype(int), 0, len(self.xy) - 1)
        j = np.minimum(i + 1, len(self.xy) - 1)
        w = np.clip(f - i, 0.0, 1.0)[:, None]
        inside = (f >= -1e-9) & (f <= len(self.xy) - 1 + 1e-9)
        ok = inside & self.valid[i] & (self.valid[j] | (w[:, 0] < 1e-9))
        nxt = np.where(self.valid[j][:, None], self.xy[j], self.xy[i])  # (w = 0 there)
        xy = np.where(ok[:, None], (1 - w) * self.xy[i] + w * nxt, np.nan)
        return xy, np.where(ok, self.heading[i], np.nan), ok


def traffic_tracks(table: TrackTable, exclude: tuple[int, ...], frame: int, frames: int,
                   case_id: int | None = None) -> tuple[Track, ...]:
    """Every track of the file (of ``case_id``'s case) other than ``exclude`` recorded at
    some frame of ``[frame, frame + frames]``."""
    out = []
    for tr in table.tracks():
        if tr.track_id in exclude or (case_id is not None and tr.case_id != case_id):
            continue
        if tr.first_frame <= frame + frames and tr.last_frame >= frame:
            out.append(tr)
    return tuple(out)


def log_obstacles(tracks, frame: int, frames: int) -> list[Obstacle]:
    """The recorded futures ``frame .. frame + frames`` of ``tracks`` (the oracle)."""
    out = []
    want = frame + np.arange(frames + 1)
    for tr in tracks:
        i = want - tr.first_frame
        ok = (i >= 0) & (i < len(tr.frames))
        if not ok.any():
            continue
        k = np.clip(i, 0, len(tr.frames) - 1)
        xy = np.where(ok[:, None], tr.xy[k], np.nan)
        out.append(Obstacle(xy, np.where(ok, tr.psi[k], np.nan), ok, tr.length, tr.width,
                            FRAME_DT, frame * FRAME_DT, tr.track_id))
    return out


def present(tracks, frame: int) -> list[Track]:
    """The tracks recorded at ``frame`` (the vehicles a predictor can see)."""
    return [tr for tr in tracks if tr.first_frame <= frame <= tr.last_frame]


def headings(xy: np.ndarray, heading0: float) -> np.ndarray:
    """``[T]`` headings along positions ``xy [T, 2]`` (the first is ``heading0``): each
    sample takes its step's direction, or keeps the previous heading when the step is
    shorter than :data:`STILL_M` (a standing vehicle's jitter has no direction)."""
    d = np.diff(xy, axis=0)
    out = np.empty(len(xy))
    out[0] = heading0
    for k in range(1, len(xy)):
        step = d[k - 1]
        out[k] = np.arctan2(step[1], step[0]) if np.hypot(*step) >= STILL_M else out[k - 1]
    return out


def obstacles_from_prediction(pred: Prediction, xy0: np.ndarray, heading0: float,
                              length: float, width: float, min_prob: float = MIN_MODE_PROB,
                              max_modes: int = MAX_MODES) -> list[Obstacle]:
    """A predicted vehicle as obstacles: each of its ``max_modes`` most likely modes with
    probability at least ``min_prob`` (always the most likely one), the present position
    ``xy0 [2]`` and heading prepended."""
    order = np.argsort(-pred.probs, kind="stable")[:max_modes]
    keep = [k for i, k in enumerate(order) if i == 0 or pred.probs[k] >= min_prob]
    out = []
    for k in keep:
        xy = np.concatenate([np.asarray(xy0, dtype=np.float64)[None], pred.modes[k]])
        out.append(Obstacle(xy, headings(xy, heading0), np.ones(len(xy), bool), length,
                            width, pred.dt, pred.t0, pred.agent_id, float(pred.probs[k])))
    return out


def vehicle_count(obstacles) -> int:
    """How many distinct vehicles ``obstacles`` describe."""
    return len({o.vehicle_id for o in obstacles})


def check_source(source: str) -> str:
    if source not in TRAFFIC_SOURCES:
        raise DataError(f"unknown traffic source {source!r} (choose from "
                        f"{', '.join(TRAFFIC_SOURCES)})")
    return source
