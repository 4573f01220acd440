"""Predictor inputs, built in numpy from tracks and a map.

A *sample* describes one target vehicle at its current frame, in world coordinates (the
network turns it into the agent-centric frame itself, see :mod:`models.net`):

* ``origin [2]``, ``heading`` — the target's current position and yaw (the agent frame);
* ``hist [H, 4]`` — its last ``H`` states (x, y, vx, vy), oldest first, ``hist_mask [H]``;
* ``nbr [N, H, 4]``, ``nbr_mask [N, H]`` — the ``N`` nearest other vehicles within
  ``neighbour_radius_m`` at the current frame, their histories over the same frames;
* ``lanes [L]`` — indices into the map's :class:`LaneBank` (-1 pads): the ``L`` lane
  centerline pieces nearest to a point ahead of the target (:func:`lane_anchor`);
* for training/evaluation, ``fut [F, 2]`` and the final heading/speed of the truth.

The lane bank cuts every lanelet centerline, resampled every ``lane_spacing_m``, into
pieces of ``lane_points`` points (consecutive pieces share an end point).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.spatial import cKDTree

from data.constants import FRAME_DT
from data.errors import require_positive
from data.maps import RoadMap
from data.refpath import ReferencePath
from data.tracks import TrackTable


@dataclass(frozen=True)
class FeatureConfig:
    history: int = 10
    future: int = 30
    neighbours: int = 8
    neighbour_radius_m: float = 30.0
    lanes: int = 16
    lane_points: int = 10
    lane_spacing_m: float = 1.0
    lane_lookahead_m: float = 20.0

    def __post_init__(self) -> None:
        require_positive(self, [f.name for f in fields(self)], ValueError)
        if self.lane_points < 2:
            raise ValueError("FeatureConfig.lane_points must be >= 2")


@dataclass(frozen=True)
class LaneBank:
    """Centerline pieces ``chunks [n, P, 2]`` (world) and a k-d tree over their points."""

    chunks: np.ndarray
    tree: cKDTree

    @classmethod
    def from_map(cls, road_map: RoadMap, cfg: FeatureConfig) -> "LaneBank":
        pieces = []
        step = cfg.lane_points - 1
        for lane in road_map.lanes:
            if len(lane.centerline) < 2:
                continue
            pts = ReferencePath(_dedupe(lane.centerline)).resampled(cfg.lane_spacing_m)
            for a in range(0, max(1, len(pts) - 1), step):
                piece = pts[a:a + cfg.lane_points]
                if len(piece) < cfg.lane_points:  # pad a short tail with its last point
                    piece = np.concatenate([piece, np.repeat(piece[-1:], cfg.lane_points
                                                             - len(piece), 0)])
                pieces.append(piece)
        chunks = np.asarray(pieces, dtype=np.float32).reshape(-1, cfg.lane_points, 2)
        return cls(chunks, cKDTree(chunks.reshape(-1, 2)))

    def select(self, anchor: np.ndarray, n: int) -> np.ndarray:
        """Indices ``[n]`` of the pieces nearest to ``anchor [2]`` (-1 pads)."""
        p = self.chunks.shape[1]
        k = min(len(self.chunks) * p, n * p * 3)
        _, idx = self.tree.query(anchor, k=k)
        idx = np.atleast_1d(idx)
        idx = idx[idx < len(self.chunks) * p] // p
        _, first = np.unique(idx, return_index=True)
        chosen = idx[np.sort(first)][:n]
        return np.concatenate([chosen, np.full(n - len(chosen), -1)]).astype(np.int32)


def _dedupe(points: np.ndarray) -> np.ndarray:
    keep = np.concatenate([[True], np.hypot(*np.diff(points, axis=0).T) > 1e-6])
    return points[keep]


def empty_samples(n: int, cfg: FeatureConfig, with_future: bool) -> dict[str, np.ndarray]:
    h, m = cfg.history, cfg.neighbours
    out = {
        "origin": np.zeros((n, 2), np.float32), "heading": np.zeros(n, np.float32),
        "hist": np.zeros((n, h, 4), np.float32), "hist_mask": np.zeros((n, h), bool),
        "nbr": np.zeros((n, m, h, 4), np.float32), "nbr_mask": np.zeros((n, m, h), bool),
        "lanes": np.full((n, cfg.lanes), -1, np.int32),
    }
    if with_future:
        out |= {"fut": np.zeros((n, cfg.future, 2), np.float32),
                "fut_heading": np.zeros(n, np.float32), "fut_speed": np.zeros(n, np.float32)}
    return out


class _FrameIndex:
    """Rows of a :class:`TrackTable` by frame (for neighbour look-ups)."""

    def __init__(self, table: TrackTable) -> None:
        c = table.columns
        self.state = np.stack([c["x"], c["y"], c["vx"], c["vy"]], axis=1).astype(np.float32)
        self.frame = c["frame_id"].astype(np.int64)
        self.track_of_row = np.repeat(np.arange(len(table)), np.diff(table.offsets))
        self.first_row = table.offsets[:-1][self.track_of_row]
        case = table.case_id if table.case_id is not None else np.zeros(len(self.frame), int)
        key = case.astype(np.int64) * 10_000_000 + self.frame
        order = np.argsort(key, kind="stable")
        self.keys, self.order = key[order], order
        self.case = case

    def rows_at(self, case: int, frame: int) -> np.ndarray:
        k = int(case) * 10_000_000 + int(frame)
        a, b = np.searchsorted(self.keys, [k, k + 1])
        return self.order[a:b]


def lane_anchor(state: np.ndarray, psi: float, cfg: FeatureConfig) -> np.ndarray:
    """Where lanes are looked up: ahead of the vehicle by half the distance it would cover
    over the horizon at its current speed (at most ``lane_lookahead_m``)."""
    ahead = min(0.5 * float(np.hypot(state[2], state[3])) * cfg.future * FRAME_DT,
                cfg.lane_lookahead_m)
    return state[:2] + ahead * np.array([np.cos(psi), np.sin(psi)], dtype=np.float32)


def _history(ix: _FrameIndex, row: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    rows = row - np.arange(h - 1, -1, -1)
    ok = rows >= ix.first_row[row]
    out = np.zeros((h, 4), np.float32)
    out[ok] = ix.state[rows[ok]]
    return out, ok


def _fill(out: dict, i: int, ix: _FrameIndex, row: int, psi: float, bank: LaneBank | None,
          cfg: FeatureConfig) -> None:
    out["origin"][i] = ix.state[row, :2]
    out["heading"][i] = psi
    out["hist"][i], out["hist_mask"][i] = _history(ix, row, cfg.history)
    others = ix.rows_at(ix.case[row], ix.frame[row])
    others = others[others != row]
    if len(others):
        d = np.hypot(*(ix.state[others, :2] - ix.state[row, :2]).T)
        near = others[np.argsort(d)][:cfg.neighbours]
        near = near[np.sort(d)[:cfg.neighbours] <= cfg.neighbour_radius_m]
        for j, r in enumerate(near):
            out["nbr"][i, j], out["nbr_mask"][i, j] = _history(ix, r, cfg.history)
    if bank is not None:
        out["lanes"][i] = bank.select(lane_anchor(ix.state[row], psi, cfg), cfg.lanes)


def windows(table: TrackTable, bank: LaneBank | None, cfg: FeatureConfig, stride: int,
            ) -> dict[str, np.ndarray]:
    """Every window of ``history + future`` consecutive frames of every vehicle, starting
    every ``stride`` frames from each track's first frame; the current frame is the
    window's ``history``-th. Also returns ``track_id [n]`` and ``frame [n]``."""
    span = cfg.history + cfg.future
    c = table.columns
    plan = []
    for t in range(len(table)):
        a, b = int(table.offsets[t]), int(table.offsets[t + 1])
        for start in range(a, b - span + 1, stride):
            plan.append(start + cfg.history - 1)
    out = empty_samples(len(plan), cfg, with_future=True)
    out["track_id"] = np.zeros(len(plan), np.int64)
    out["frame"] = np.zeros(len(plan), np.int64)
    ix = _FrameIndex(table)
    for i, row in enumerate(plan):
        _fill(out, i, ix, row, float(c["psi_rad"][row]), bank, cfg)
        fut = slice(row + 1, row + 1 + cfg.future)
        out["fut"][i] = ix.state[fut, :2]
        last = row + cfg.future
        out["fut_heading"][i] = c["psi_rad"][last]
        out["fut_speed"][i] = np.hypot(c["vx"][last], c["vy"][last])
        out["track_id"][i] = int(c["track_id"][row])
        out["frame"][i] = int(c["frame_id"][row])
    return out


def sample_at(table: TrackTable, track_id: int, frame: int, bank: LaneBank | None,
              cfg: FeatureConfig, case_id: int | None = None) -> dict[str, np.ndarray]:
    """The sample (batch of one) of vehicle ``track_id`` at ``frame``, from its recorded
    history and neighbours (shorter histories are masked)."""
    row = table.row_of(track_id, frame, case_id)
    out = empty_samples(1, cfg, with_future=False)
    _fill(out, 0, _FrameIndex(table), row, float(table.columns["psi_rad"][row]), bank, cfg)
    return out


def samples_at(table: TrackTable, track_ids, frame: int, bank: LaneBank | None,
               cfg: FeatureConfig, case_id: int | None = None,
               index: "_FrameIndex | None" = None) -> dict[str, np.ndarray]:
    """:func:`sample_at` of several vehicles at one frame (a batch of ``len(track_ids)``);
    ``index``: a :func:`frame_index` of ``table`` to reuse across calls."""
    ix = index or _FrameIndex(table)
    out = empty_samples(len(track_ids), cfg, with_future=False)
    for i, tid in enumerate(track_ids):
        row = table.row_of(tid, frame, case_id)
        _fill(out, i, ix, row, float(table.columns["psi_rad"][row]), bank, cfg)
    return out


def frame_index(table: TrackTable) -> _FrameIndex:
    """The rows of ``table`` by frame, for repeated :func:`samples_at` calls."""
    return _FrameIndex(table)


def sample_from_history(target: np.ndarray, heading: float, others: list[np.ndarray],
                        bank: LaneBank | None, cfg: FeatureConfig) -> dict[str, np.ndarray]:
    """A sample (batch of one) from states ``target [h, 4]`` (x, y, vx, vy; oldest first,
    the current state last) and the other vehicles' ``[h_i, 4]`` over the same frames
    (ending at the current frame); shorter histories are padded at the front and masked.
    Used for simulated histories in closed loop."""
    out = empty_samples(1, cfg, with_future=False)
    h = cfg.history

    def put(dst, mask, states):
        states = np.asarray(states, dtype=np.float32)[-h:]
        dst[h - len(states):] = states
        mask[h - len(states):] = True

    put(out["hist"][0], out["hist_mask"][0], target)
    cur = np.asarray(target[-1], dtype=np.float32)
    out["origin"][0], out["heading"][0] = cur[:2], heading
    near = sorted(others, key=lambda o: float(np.hypot(*(np.asarray(o)[-1, :2] - cur[:2]))))
    near = [o for o in near if np.hypot(*(np.asarray(o)[-1, :2] - cur[:2]))
            <= cfg.neighbour_radius_m][:cfg.neighbours]
    for j, o in enumerate(near):
        put(out["nbr"][0, j], out["nbr_mask"][0, j], o)
    if bank is not None:
        out["lanes"][0] = bank.select(lane_anchor(cur, heading, cfg), cfg.lanes)
    return out


def concat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Joins sample dicts along the first axis."""
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
