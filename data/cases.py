"""Cases of the INTERPRET multi-agent track cut from a track file (issue 47).

The track predicts, jointly, every vehicle of a case that is fully observed over its
1 s of history and 3 s of future (10 + 30 frames at 10 Hz), except the case's
*interesting agent* (its ego, predicted but never scored). Its validation cases come
from the v1.2 release's CSVs (``case_id``, and in the test split the flags
``track_to_predict`` / ``interesting_agent``); the v1.0 recordings here have neither, so
cases are cut from each file by one documented rule (:func:`cut_cases`):

* **windows**: frames ``[f, f + 40)`` for ``f = first frame + k * stride`` (``stride`` 40
  by default: consecutive, non-overlapping 4 s windows, so that no two cases share a
  second of the truth and the cases are as independent as the recording allows);
* **agents**: every vehicle recorded at all 40 frames of the window (the track's
  "fully observable during the 1 + 3 seconds");
* **the interesting agent**: the agent with the most others within
  :data:`NEAR_M` at the window's present frame (its 10th), ties to the lower track id —
  read at the present only, never from the future: the most interactive vehicle, as an
  ego the track would centre a case on;
* **kept**: windows with at least ``min_scored`` scored agents (2: joint prediction
  needs two).

A v1.2 table (``case_id``) is cut by its own cases instead: each case's window is its
frames, its agents those observed throughout, its interesting agent the flag where the
file carries it (else the rule above), ``track_to_predict`` restricting the agents where
present.

Shapes: a :class:`Case` of ``N`` agents holds ``xy [N, 40, 2]`` (m), ``psi [N, 40]``
(rad), ``speed [N, 40]`` (m/s) and ``sizes [N, 2]`` (length, width, m); ``past`` and
``future`` split them at the present frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tracks import TrackTable

HISTORY, FUTURE = 10, 30
NEAR_M = 30.0


@dataclass(frozen=True)
class CaseConfig:
    """How cases are cut (module docstring)."""

    stride: int = HISTORY + FUTURE
    min_scored: int = 2

    def __post_init__(self) -> None:
        if not (isinstance(self.stride, int) and self.stride >= 1):
            raise ValueError("CaseConfig.stride: a whole number of frames >= 1")
        if not (isinstance(self.min_scored, int) and self.min_scored >= 1):
            raise ValueError("CaseConfig.min_scored: >= 1")


@dataclass(frozen=True)
class Case:
    """One case: its file, the present frame (the history's last), the agents' track ids
    (``interesting`` the index of the ego, unscored) and their states over the window
    (module docstring)."""

    file: int
    frame: int
    track_ids: tuple
    interesting: int
    xy: np.ndarray
    psi: np.ndarray
    speed: np.ndarray
    sizes: np.ndarray
    case_id: int | None = None

    @property
    def n(self) -> int:
        return len(self.track_ids)

    @property
    def scored(self) -> np.ndarray:
        """``[N]`` bool: the agents the metrics score (all but the interesting one)."""
        out = np.ones(self.n, bool)
        out[self.interesting] = False
        return out

    @property
    def present(self) -> tuple:
        """The agents at the present frame: ``(positions [N, 2], headings [N], speeds [N],
        sizes [N, 2])``."""
        now = HISTORY - 1
        return self.xy[:, now], self.psi[:, now], self.speed[:, now], self.sizes

    @property
    def future(self) -> np.ndarray:
        """``[N, 30, 2]``: the recorded futures (scored only)."""
        return self.xy[:, HISTORY:]

    def to_json(self) -> dict:
        return {"file": self.file, "frame": self.frame, "track_ids": list(self.track_ids),
                "interesting": int(self.track_ids[self.interesting]),
                **({"case_id": self.case_id} if self.case_id is not None else {})}


def _window(table: TrackTable, rows: list[int], first: int) -> dict:
    """The agents' states over ``[first, first + 40)``: ``rows`` their track positions."""
    c, span = table.columns, HISTORY + FUTURE
    idx = [int(table.offsets[i]) + first - int(c["frame_id"][table.offsets[i]]) + np.arange(span)
           for i in rows]
    idx = np.stack(idx)  # [N, 40] rows of the table
    return {"xy": np.stack([c["x"][idx], c["y"][idx]], -1),
            "psi": c["psi_rad"][idx].astype(float),
            "speed": np.hypot(c["vx"][idx], c["vy"][idx]),
            "sizes": np.stack([c["length"][idx[:, 0]], c["width"][idx[:, 0]]], -1)}


def most_interactive(xy_now: np.ndarray, track_ids) -> int:
    """The index of the agent with the most others within :data:`NEAR_M` at the present
    (``xy_now [N, 2]``), ties to the lower track id."""
    d = np.linalg.norm(xy_now[:, None] - xy_now[None], axis=-1)
    near = (d < NEAR_M).sum(1) - 1
    order = sorted(range(len(track_ids)), key=lambda i: (-near[i], track_ids[i]))
    return order[0]


def cut_cases(table: TrackTable, file: int, cfg: CaseConfig = CaseConfig()) -> list[Case]:
    """The file's cases (module docstring), in frame order."""
    if table.case_id is not None:
        return _v12_cases(table, file, cfg)
    span = HISTORY + FUTURE
    starts = table.offsets[:-1]
    first = table.columns["frame_id"][starts].astype(np.int64)
    last = table.columns["frame_id"][table.offsets[1:] - 1].astype(np.int64)
    out = []
    for f in range(int(first.min()), int(last.max()) - span + 2, cfg.stride):
        rows = [i for i in np.flatnonzero((first <= f) & (last >= f + span - 1))]
        if len(rows) < cfg.min_scored + 1:
            continue
        w = _window(table, rows, f)
        ids = tuple(int(table.columns["track_id"][starts[i]]) for i in rows)
        ego = most_interactive(w["xy"][:, HISTORY - 1], ids)
        out.append(Case(file, f + HISTORY - 1, ids, ego, **w))
    return out


def _v12_cases(table: TrackTable, file: int, cfg: CaseConfig) -> list[Case]:
    """A v1.2 table's own cases (module docstring)."""
    c, span = table.columns, HISTORY + FUTURE
    starts = table.offsets[:-1]
    case = table.case_id[starts]
    out = []
    for cid in np.unique(case):
        pos = np.flatnonzero(case == cid)
        first = int(c["frame_id"][table.offsets[pos]].min())
        full = [i for i in pos if c["frame_id"][table.offsets[i]] <= first
                and c["frame_id"][table.offsets[i + 1] - 1] >= first + span - 1]
        if "track_to_predict" in c:
            full = [i for i in full if c["track_to_predict"][table.offsets[i]] > 0]
        if len(full) < cfg.min_scored + 1:
            continue
        w = _window(table, full, first)
        ids = tuple(int(c["track_id"][starts[i]]) for i in full)
        flagged = [k for k, i in enumerate(full) if "interesting_agent" in c
                   and c["interesting_agent"][table.offsets[i]] > 0]
        ego = flagged[0] if flagged else most_interactive(w["xy"][:, HISTORY - 1], ids)
        out.append(Case(file, first + HISTORY - 1, ids, ego, **w, case_id=int(cid)))
    return out
