"""Window sets from INTERACTION track files, with an on-disk feature cache.

A :class:`WindowSet` joins the windows of many files: their sample arrays (see
:mod:`models.features`), one lane bank per scenario concatenated into ``chunks`` (each
sample's lane indices offset into it), and ``source [n]`` naming each sample's
``(scenario, file)`` through ``sources``.

The features of one file are cached as ``.npz`` under ``cache_dir`` keyed by the file's
path, size and modification time, the feature config, the stride and
:data:`FEATURE_VERSION`; a second run over the same files starts without re-extracting.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from data.dataset import Dataset
from data.outputs import write_atomic
from data.maps import check_covers, load_map
from data.tracks import load_tracks
from models.features import FeatureConfig, LaneBank, concat, empty_samples, windows

FEATURE_VERSION = 2


def default_cache_dir() -> Path:
    return Path(os.environ.get("PHMCTS_CACHE", Path.home() / ".cache" / "phmcts"))


@dataclass(frozen=True)
class WindowSet:
    samples: dict
    chunks: np.ndarray
    source: np.ndarray
    sources: tuple

    def __len__(self) -> int:
        return len(self.samples["origin"])

    def subset(self, idx: np.ndarray) -> "WindowSet":
        return WindowSet({k: v[idx] for k, v in self.samples.items()}, self.chunks,
                         self.source[idx], self.sources)


def _cache_key(path: Path, cfg: FeatureConfig, stride: int, map_path: Path | None) -> str:
    st = path.stat()
    mst = map_path.stat() if map_path else None
    doc = {"path": str(path.resolve()), "size": st.st_size, "mtime": st.st_mtime_ns,
           "map": str(map_path.resolve()) if map_path else None,
           "map_mtime": mst.st_mtime_ns if mst else None,
           "cfg": asdict(cfg), "stride": stride, "version": FEATURE_VERSION}
    return hashlib.sha1(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:20]


def _cached(target: Path, cfg: FeatureConfig) -> dict | None:
    """A cache entry's windows, or None where it is damaged (truncated, or holding other
    arrays or shapes than :func:`models.features.windows` makes): then it is rebuilt."""
    like = empty_samples(0, cfg, with_future=True) | {"track_id": np.zeros(0, np.int64),
                                                      "frame": np.zeros(0, np.int64)}
    try:
        with np.load(target) as z:
            out = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None
    n = {len(v) for v in out.values()}
    if set(out) != set(like) or len(n) != 1 or any(
            out[k].shape[1:] != v.shape[1:] or out[k].dtype != v.dtype for k, v in like.items()):
        return None
    return out


def _file_windows(path: Path, bank: LaneBank | None, map_path: Path | None,
                  cfg: FeatureConfig, stride: int, cache_dir: Path | None,
                  road_map=None) -> dict:
    """The windows of one track file, from the cache where a whole entry is there; a
    file read anew is checked against ``road_map`` (the tracks must lie on it, as every
    other command checks, :func:`data.maps.check_covers`)."""
    target = None
    if cache_dir is not None:
        target = cache_dir / f"win_{_cache_key(path, cfg, stride, map_path)}.npz"
        if target.is_file() and (hit := _cached(target, cfg)) is not None:
            return hit
    table = load_tracks(path)
    if road_map is not None:
        check_covers(road_map, np.stack([table.columns["x"], table.columns["y"]], 1),
                     str(path))
    out = windows(table, bank, cfg, stride)
    if target is not None:
        try:
            write_atomic(target, lambda tmp: np.savez(tmp, **out))
        except OSError:  # (a read-only or full cache: the run goes on without it)
            pass
    return out


def build_windows(data_root: str | Path, files: dict[str, list[int]], cfg: FeatureConfig,
                  stride: int, cache_dir: Path | None = None, progress: bool = True,
                  ) -> WindowSet:
    """Windows of ``files`` (``{scenario: [file index, ...]}``) every ``stride`` frames."""
    ds = Dataset.open(data_root)
    parts, banks, src, names = [], [], [], []
    offset = 0
    jobs = [(s, f) for s, fs in files.items() for f in fs]
    bar = tqdm(jobs, desc="windows", unit="file", disable=not progress or None)
    bank_of: dict[str, tuple[LaneBank | None, int, Path | None]] = {}
    for scenario, f in bar:
        if scenario not in bank_of:
            mp = ds.map_path(scenario)
            road_map = load_map(mp) if mp else None
            bank = LaneBank.from_map(road_map, cfg) if mp else None
            bank_of[scenario] = (bank, offset, mp, road_map)
            if bank is not None:
                banks.append(bank.chunks)
                offset += len(bank.chunks)
        bank, off, mp, road_map = bank_of[scenario]
        w = _file_windows(ds.track_file(scenario, f), bank, mp, cfg, stride, cache_dir,
                          road_map)
        w["lanes"] = np.where(w["lanes"] >= 0, w["lanes"] + off, -1).astype(np.int32)
        parts.append(w)
        src.append(np.full(len(w["origin"]), len(names), np.int32))
        names.append((scenario, f))
    if not parts:
        raise ValueError("no track files selected")
    chunks = (np.concatenate(banks) if banks
              else np.zeros((1, cfg.lane_points, 2), np.float32))
    return WindowSet(concat(parts), chunks.astype(np.float32), np.concatenate(src),
                     tuple(names))
