"""INTERACTION track files: loading, validation and per-vehicle access.

Two CSV flavours are read:

* v1.0 recorded track files, ``recorded_trackfiles/<scenario>/vehicle_tracks_NNN.csv``,
  columns :data:`COLUMNS`;
* v1.2 prediction-split files (``train/<scenario>_train.csv`` ...), the same columns led
  by ``case_id``; track ids are only unique within a case, so a track is keyed by
  ``(case_id, track_id)``. The test split's two extra flags ``track_to_predict`` and
  ``interesting_agent`` are accepted there.

Validation is strict: a file that is not UTF-8 text (a leading byte-order mark is
allowed), missing or extra columns, a non-numeric or NaN value, a duplicate (track,
frame), a non-monotonic or gapped frame sequence inside a track, or a value no vehicle
has (:data:`LIMITS`: coordinates beyond 10,000 km, a velocity component over 100 m/s, a
vehicle longer than 30 m or wider than 6 m or of non-positive size, a heading beyond
±100 rad, an id, frame or timestamp that is negative or beyond 2^53) raises
:class:`~data.errors.TrackFormatError` naming file, line (1-based, the header is line 1)
and column. Nothing is returned half-loaded. Rows of
non-vehicle agents (``pedestrian/bicycle`` in v1.2, which carry empty sizes) are dropped
before validation: the planner and predictor model vehicles only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .constants import FRAME_DT  # noqa: F401  (re-exported: data.tracks.FRAME_DT)
from .errors import TrackFormatError

COLUMNS = ("track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy",
           "psi_rad", "length", "width")
CASE_COLUMN = "case_id"
V12_TEST_FLAGS = ("track_to_predict", "interesting_agent")
NUMERIC = tuple(c for c in COLUMNS if c != "agent_type")
INTEGER = ("track_id", "frame_id", "timestamp_ms")
NON_VEHICLE_TYPES = ("pedestrian/bicycle", "pedestrian", "bicycle")
MAX_ID = 2.0 ** 53  # integers beyond this are not exact in float64
# (low, high) of every numeric column, inclusive: beyond them no vehicle is recorded
LIMITS = {"x": (-1e7, 1e7), "y": (-1e7, 1e7), "vx": (-100.0, 100.0),
          "vy": (-100.0, 100.0), "psi_rad": (-100.0, 100.0), "length": (1e-3, 30.0),
          "width": (1e-3, 6.0), "track_id": (0, MAX_ID), "frame_id": (0, MAX_ID),
          "timestamp_ms": (0, MAX_ID), CASE_COLUMN: (0, MAX_ID)}
ENCODING = "utf-8-sig"  # UTF-8, a leading byte-order mark dropped


@dataclass(frozen=True)
class Track:
    """One vehicle's consecutive recorded states.

    Shapes: ``frames [n]`` (int), ``xy [n, 2]``, ``vxy [n, 2]``, ``psi [n]``; ``t``
    returns seconds ``[n]``. ``length``/``width`` in metres.
    """

    track_id: int
    case_id: int | None
    frames: np.ndarray
    xy: np.ndarray
    vxy: np.ndarray
    psi: np.ndarray
    length: float
    width: float

    @property
    def first_frame(self) -> int:
        return int(self.frames[0])

    @property
    def last_frame(self) -> int:
        return int(self.frames[-1])

    @property
    def t(self) -> np.ndarray:
        return self.frames * FRAME_DT

    @property
    def speed(self) -> np.ndarray:
        return np.hypot(self.vxy[:, 0], self.vxy[:, 1])

    def index(self, frame: int) -> int:
        """Row of ``frame`` in this track; :class:`KeyError` if not observed."""
        i = int(frame) - self.first_frame
        if not 0 <= i < len(self.frames):
            raise KeyError(f"track {self.track_id} is not observed at frame {frame}")
        return i

    def observed(self, first: int, last: int) -> bool:
        """Whether every frame in ``[first, last]`` is recorded."""
        return self.first_frame <= first and last <= self.last_frame


@dataclass(frozen=True)
class TrackTable:
    """All vehicle rows of one file, sorted by (case, track, frame).

    ``columns`` maps each numeric column name to an array ``[N]``; ``case_id`` is ``[N]``
    or ``None`` for v1.0 files. ``offsets [n_tracks + 1]`` delimit the tracks.
    """

    source: str
    columns: dict
    case_id: np.ndarray | None
    offsets: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.columns["frame_id"])
        if any(len(v) != n for v in self.columns.values()):
            raise ValueError("TrackTable columns differ in length")
        if self.offsets[0] != 0 or self.offsets[-1] != n:
            raise ValueError("TrackTable offsets do not span the rows")

    def __len__(self) -> int:
        return len(self.offsets) - 1

    @property
    def n_rows(self) -> int:
        return int(self.offsets[-1])

    def track(self, i: int) -> Track:
        """The ``i``-th track in sorted order."""
        a, b = int(self.offsets[i]), int(self.offsets[i + 1])
        c = self.columns
        return Track(
            track_id=int(c["track_id"][a]),
            case_id=None if self.case_id is None else int(self.case_id[a]),
            frames=c["frame_id"][a:b].astype(np.int64),
            xy=np.stack([c["x"][a:b], c["y"][a:b]], axis=1),
            vxy=np.stack([c["vx"][a:b], c["vy"][a:b]], axis=1),
            psi=c["psi_rad"][a:b].copy(),
            length=float(c["length"][a]),
            width=float(c["width"][a]),
        )

    def tracks(self) -> list[Track]:
        return [self.track(i) for i in range(len(self))]

    def position(self, track_id: int, case_id: int | None = None) -> int:
        """Sorted position of the track with this id (and case, for v1.2 files)."""
        starts = self.offsets[:-1]
        hit = self.columns["track_id"][starts] == track_id
        if self.case_id is not None and case_id is not None:
            hit &= self.case_id[starts] == case_id
        found = np.flatnonzero(hit)
        if len(found) == 0:
            raise KeyError(f"no track {track_id} in {self.source}")
        return int(found[0])

    def by_id(self, track_id: int, case_id: int | None = None) -> Track:
        """The track with this id (and case, for v1.2 files)."""
        return self.track(self.position(track_id, case_id))

    def row_of(self, track_id: int, frame: int, case_id: int | None = None) -> int:
        """Row (in sorted order) of a track's state at ``frame``; :class:`KeyError` if absent."""
        i = self.position(track_id, case_id)
        return int(self.offsets[i]) + self.track(i).index(frame)


def _check_header(path: Path, header: list[str]) -> tuple[bool, list[str]]:
    has_case = bool(header) and header[0] == CASE_COLUMN
    expected = [CASE_COLUMN, *COLUMNS] if has_case else list(COLUMNS)
    got = list(header)
    if has_case and got[len(expected):] == list(V12_TEST_FLAGS):
        got = got[:len(expected)]
    missing = [c for c in expected if c not in got]
    if missing:
        raise TrackFormatError(path, f"missing column(s) {', '.join(missing)}", line=1)
    extra = [c for c in got if c not in expected]
    if extra:
        raise TrackFormatError(path, f"unexpected column(s) {', '.join(extra)}", line=1)
    if got != expected:
        raise TrackFormatError(path, f"columns out of order; expected {','.join(expected)}",
                               line=1)
    return has_case, header


MAX_TRACK_BYTES = 1 << 30  # 1 GiB (the largest track file of the release here is 3 MB)
MAX_LINE_BYTES = 1 << 16  # a row is about 100 bytes; a 1e9-byte line once exhausted memory


def _check_line_lengths(path: Path, chunk: int = 1 << 22) -> None:
    """Fails on the first line longer than :data:`MAX_LINE_BYTES` before the parser reads
    it whole (one streaming pass, a few ms per MB)."""
    if not path.is_file():
        return
    run, line = 0, 1  # bytes since the last newline; the current line number
    with open(path, "rb") as f:
        while block := f.read(chunk):
            nl = np.flatnonzero(np.frombuffer(block, np.uint8) == 10)
            ends = np.concatenate([[-1], nl, [len(block)]])
            lengths = np.diff(ends) - 1
            lengths[0] += run
            long = np.flatnonzero(lengths[:-1] > MAX_LINE_BYTES) if len(nl) else []
            if len(long) or lengths[-1] > MAX_LINE_BYTES:
                k = int(long[0]) if len(long) else len(nl)
                raise TrackFormatError(path, f"a line longer than {MAX_LINE_BYTES:,} bytes "
                                             "(not a track file)", line=line + k)
            run = int(lengths[-1]) if len(nl) else run + len(block)
            line += len(nl)


def _read_header(path: Path) -> list[str]:
    if path.exists() and not path.is_dir():
        if not path.is_file():  # a pipe or device would hang or never end
            raise TrackFormatError(path, "not a regular file (a pipe or a device)")
        if path.stat().st_size > MAX_TRACK_BYTES:
            raise TrackFormatError(path, f"{path.stat().st_size:,} bytes: a track file is at "
                                         f"most {MAX_TRACK_BYTES:,}")
        _check_line_lengths(path)
    try:
        with open(path, encoding=ENCODING) as f:
            first = f.readline()
    except FileNotFoundError:
        raise TrackFormatError(path, "file not found") from None
    except IsADirectoryError:
        raise TrackFormatError(path, "is a folder, not a track file") from None
    except UnicodeDecodeError:
        raise TrackFormatError(path, "not UTF-8 text", line=_first_non_utf8_line(path)) \
            from None
    except OSError as e:
        raise TrackFormatError(path, f"cannot read ({e.strerror})") from None
    if not first.strip():
        raise TrackFormatError(path, "empty file (no header)", line=1)
    return [c.strip() for c in first.strip().split(",")]


def _parse(path: Path, names: list[str]) -> pd.DataFrame:
    """Fast typed parse; on failure, a slow pass locates the offending cell."""
    numeric = [c for c in names if c != "agent_type"]
    try:
        df = pd.read_csv(path, dtype={c: np.float64 for c in numeric} | {"agent_type": str},
                         engine="c", skipinitialspace=True, encoding=ENCODING)
    except UnicodeDecodeError:
        raise TrackFormatError(path, "not UTF-8 text", line=_first_non_utf8_line(path)) \
            from None
    except (ValueError, pd.errors.ParserError) as e:
        _locate_bad_cell(path, numeric, e)
        raise TrackFormatError(path, f"malformed CSV ({e})") from None
    if len(df) == 0:
        raise TrackFormatError(path, "no data rows")
    return df


def _line(path, row) -> int:
    """The file line (from 1) of data row ``row`` (from 0), counting the blank lines the
    parser skips; ``row + 2`` for a table not read from a file. Only on an error."""
    p = Path(path)
    if p.is_file():
        seen = -1
        with open(p, "rb") as f:
            next(f, None)  # the header
            for k, raw in enumerate(f, start=2):
                if raw.strip():
                    seen += 1
                    if seen == int(row):
                        return k
    return int(row) + 2


def _first_non_utf8_line(path: Path) -> int:
    for k, line in enumerate(path.read_bytes().split(b"\n")):
        try:
            line.decode("utf-8")
        except UnicodeDecodeError:
            return k + 1
    return 1


def _locate_bad_cell(path: Path, numeric: list[str], err: Exception) -> None:
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, engine="c",
                          encoding=ENCODING)
    except pd.errors.ParserError as e:
        raise TrackFormatError(path, f"malformed CSV ({str(e).strip()})") from None
    for col in numeric:
        vals = pd.to_numeric(raw[col].str.strip(), errors="coerce")
        bad = np.flatnonzero(vals.isna().to_numpy() & (raw[col].str.strip() != "").to_numpy())
        if len(bad):
            row = int(bad[0])
            raise TrackFormatError(path, f"non-numeric value {raw[col].iloc[row]!r}",
                                   line=_line(path, row), column=col)


def _validate_values(path: Path, df: pd.DataFrame, names: list[str]) -> None:
    for col in names:
        if col == "agent_type":
            continue
        v = df[col].to_numpy(np.float64)
        nan = np.flatnonzero(~np.isfinite(v))
        if len(nan):
            raise TrackFormatError(path, "missing, NaN or infinite value",
                                   line=_line(path, df.index[nan[0]]), column=col)
        if col in INTEGER or col == CASE_COLUMN:
            frac = np.flatnonzero(v != np.round(v))
            if len(frac):
                raise TrackFormatError(path, f"expected an integer, got {v[frac[0]]}",
                                       line=_line(path, df.index[frac[0]]), column=col)
    for col in ("length", "width"):
        bad = np.flatnonzero(df[col].to_numpy(np.float64) <= 0)
        if len(bad):
            raise TrackFormatError(path, f"vehicle size must be positive, got "
                                   f"{df[col].iloc[bad[0]]}",
                                   line=_line(path, df.index[bad[0]]), column=col)
    for col in (c for c in names if c in LIMITS):
        lo, hi = LIMITS[col]
        v = df[col].to_numpy(np.float64)
        bad = np.flatnonzero((v < lo) | (v > hi))
        if len(bad):
            raise TrackFormatError(path, f"{v[bad[0]]:g} is not a value a vehicle has "
                                   f"(expected {lo:g} to {hi:g})",
                                   line=_line(path, df.index[bad[0]]), column=col)


def _validate_clock(path, df: pd.DataFrame) -> None:
    """``timestamp_ms`` runs with ``frame_id`` on the release's 10 Hz clock: ``timestamp_ms
    - 100 frame_id`` is one number in a file (0 in the release; all-zero timestamps were
    accepted)."""
    off = df["timestamp_ms"].to_numpy(np.float64) - 1000 * FRAME_DT * \
        df["frame_id"].to_numpy(np.float64)
    bad = np.flatnonzero(np.abs(off - off[0]) > 0.5)
    if len(bad):
        raise TrackFormatError(path, f"timestamp_ms does not run with frame_id at 10 Hz "
                               f"({df['timestamp_ms'].iloc[bad[0]]:.0f} ms at frame "
                               f"{df['frame_id'].iloc[bad[0]]:.0f})",
                               line=_line(path, df.index[bad[0]]), column="timestamp_ms")


def _validate_frames(path: Path, case: np.ndarray, track: np.ndarray,
                     frame: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Checks frame order per track in file order; returns the sorting permutation."""
    same = (case[1:] == case[:-1]) & (track[1:] == track[:-1])
    back = np.flatnonzero(same & (frame[1:] < frame[:-1]))
    if len(back):
        i = back[0] + 1
        raise TrackFormatError(path, f"frames not increasing in track {int(track[i])} "
                               f"({int(frame[i - 1])} then {int(frame[i])})",
                               line=_line(path, rows[i]), column="frame_id")
    order = np.lexsort((frame, track, case))
    c, tr, fr = case[order], track[order], frame[order]
    same = (c[1:] == c[:-1]) & (tr[1:] == tr[:-1])
    step = fr[1:] - fr[:-1]
    dup = np.flatnonzero(same & (step == 0))
    if len(dup):
        i = order[dup[0] + 1]
        raise TrackFormatError(path, f"duplicate frame {int(frame[i])} of track "
                               f"{int(track[i])}", line=_line(path, rows[i]),
                               column="frame_id")
    gap = np.flatnonzero(same & (step > 1))
    if len(gap):
        i = order[gap[0] + 1]
        raise TrackFormatError(path, f"gap in track {int(track[i])}: frame "
                               f"{int(fr[gap[0]])} is followed by {int(fr[gap[0] + 1])}",
                               line=_line(path, rows[i]), column="frame_id")
    return order


def load_tracks(path: str | Path) -> TrackTable:
    """Reads and validates one track CSV (v1.0 or v1.2); vehicles only.

    Raises :class:`~data.errors.TrackFormatError` for any format violation.
    """
    path = Path(path)
    header = _read_header(path)
    _check_header(path, header)
    return table_from_frame(_parse(path, header), str(path))


def table_from_frame(df: pd.DataFrame, source: str = "<memory>") -> TrackTable:
    """Validates rows in the CSV's columns (``df.index`` = data row number from 0)."""
    header = list(df.columns)
    has_case, _ = _check_header(Path(source), header)
    kind = df["agent_type"].astype(str).str.strip()
    empty = np.flatnonzero(kind.isin(("", "nan")).to_numpy() | df["agent_type"].isna().to_numpy())
    if len(empty):  # (was read as a vehicle)
        raise TrackFormatError(source, "empty agent_type",
                               line=_line(source, df.index[empty[0]]), column="agent_type")
    df = df[~kind.isin(NON_VEHICLE_TYPES).to_numpy()]
    if len(df) == 0:
        raise TrackFormatError(source, "no vehicle rows")
    names = [CASE_COLUMN, *COLUMNS] if has_case else list(COLUMNS)
    _validate_values(source, df, names)
    _validate_clock(source, df)
    rows = df.index.to_numpy()
    case = df[CASE_COLUMN].to_numpy(np.float64) if has_case else np.zeros(len(df))
    order = _validate_frames(source, case, df["track_id"].to_numpy(np.float64),
                             df["frame_id"].to_numpy(np.float64), rows)
    cols = {c: df[c].to_numpy(np.float64)[order] for c in NUMERIC}
    case_sorted = case[order]
    key_change = np.flatnonzero((np.diff(cols["track_id"]) != 0) | (np.diff(case_sorted) != 0))
    offsets = np.concatenate([[0], key_change + 1, [len(order)]]).astype(np.int64)
    return TrackTable(source=source, columns=cols,
                      case_id=case_sorted.astype(np.int64) if has_case else None,
                      offsets=offsets)
