"""The INTERACTION release layout: scenarios, track files, maps and the official split.

Layout (v1.0, what an official download unpacks to)::

    <root>/maps/<scenario>.osm
    <root>/recorded_trackfiles/<scenario>/vehicle_tracks_NNN.csv
    <root>/recorded_trackfiles/validation-set-list_INTERACTION-dataset_v1.txt

and, where present, the v1.2 prediction split ``<root>/{train,val}/<scenario>_{train,val}.csv``.
No scenario name, file count or coordinate is assumed: scenarios are whatever folders
exist under ``recorded_trackfiles`` (or files under ``train``/``val``).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from .errors import DataError

TRACK_RE = re.compile(r"^vehicle_tracks_(\d+)\.csv$")
MAX_FILE_INDEX = 99_999  # a --files list's bound (the release numbers its files 000-...)
VAL_LIST_NAME = "validation-set-list_INTERACTION-dataset_v1.txt"
SPLITS = ("train", "val", "all")


def parse_validation_list(path: str | Path) -> dict[str, set[int]]:
    """Parses the official validation list into ``{scenario: {file index, ...}}``.

    The file alternates a scenario line with its ``vehicle_tracks_NNN`` lines; blank
    lines separate scenarios.
    """
    out: dict[str, set[int]] = {}
    current = None
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        line = Path(path).read_bytes()[:e.start].count(b"\n") + 1
        raise DataError(f"{path}, line {line}: not UTF-8 text (byte {e.object[e.start]:#x})"
                        ) from None
    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            current = None
            continue
        m = re.match(r"^vehicle_tracks_(\d+)(\.csv)?$", line)
        if m and current is not None:
            out[current].add(int(m.group(1)))
        elif m:
            raise DataError(f"{path}: file entry {line!r} before any scenario name")
        else:
            current = line
            out.setdefault(current, set())
    return out


@dataclass(frozen=True)
class Dataset:
    """An INTERACTION folder in the official layout."""

    root: Path

    @classmethod
    def open(cls, root: str | Path) -> "Dataset":
        root = Path(root)
        if not root.is_dir():
            raise DataError(f"data root {root} is not a folder")
        if not (root / "recorded_trackfiles").is_dir() and not (root / "train").is_dir():
            raise DataError(f"data root {root} has neither recorded_trackfiles/ nor train/ "
                            "(expected the INTERACTION release layout)")
        return cls(root)

    @property
    def tracks_dir(self) -> Path:
        return self.root / "recorded_trackfiles"

    def scenarios(self) -> list[str]:
        """Scenario names with recorded track files, sorted."""
        if not self.tracks_dir.is_dir():
            return []
        return sorted(p.name for p in self.tracks_dir.iterdir()
                      if p.is_dir() and any(TRACK_RE.match(f.name) for f in p.iterdir()))

    def check_scenario(self, scenario: str) -> str:
        names = self.scenarios()
        if scenario not in names:
            known = ", ".join(names) or "none"
            raise DataError(f"unknown scenario {scenario!r} in {self.root} (found: {known})")
        return scenario

    def track_files(self, scenario: str) -> dict[int, Path]:
        """``{file index: path}`` of the scenario's ``vehicle_tracks_NNN.csv``."""
        self.check_scenario(scenario)
        found: dict[int, Path] = {}
        for f in sorted((self.tracks_dir / scenario).iterdir()):
            m = TRACK_RE.match(f.name)
            if m:
                i = int(m.group(1))
                if i in found:
                    raise DataError(f"{found[i].name} and {f.name} in {f.parent} are both "
                                    f"track file {i:03d}: keep one")
                found[i] = f
        return dict(sorted(found.items()))

    def track_file(self, scenario: str, index: int) -> Path:
        files = self.track_files(scenario)
        if index not in files:
            raise DataError(f"scenario {scenario} has no vehicle_tracks_{index:03d}.csv "
                            f"(files: {format_file_list(files)})")
        return files[index]

    def chosen_files(self, scenario: str, text: str) -> list[int]:
        """The file indices a ``--files`` value such as ``0,3,5-7`` names
        (:func:`parse_file_list`), each checked to be one of the scenario's track files:
        a missing one is one line before any work."""
        files = parse_file_list(text)
        for f in files:
            self.track_file(scenario, f)
        return files

    def files_of_one(self, scenarios, text: str) -> list[int]:
        """:meth:`chosen_files` of the one scenario a ``--files`` value names files of
        (``scenarios`` holding more or fewer than one: one line)."""
        if len(scenarios) != 1:
            raise DataError("--files names the files of exactly one --scenario")
        return self.chosen_files(scenarios[0], text)

    def map_path(self, scenario: str) -> Path | None:
        """The scenario's map, ``None`` if absent (a folder in its place is an error)."""
        return _optional_file(self.root / "maps" / f"{scenario}.osm", "map")

    def validation_files(self, scenario: str) -> set[int]:
        """Official validation file indices of the scenario (empty if no list)."""
        p = _optional_file(self.tracks_dir / VAL_LIST_NAME, "validation list")
        if p is None:
            return set()
        return parse_validation_list(p).get(scenario, set())

    def split_files(self, scenario: str, split: str) -> list[int]:
        """File indices of ``split`` (``train``, ``val`` or ``all``) per the official list."""
        if split not in SPLITS:
            raise DataError(f"unknown split {split!r} (choose from {', '.join(SPLITS)})")
        files = list(self.track_files(scenario))
        if split == "all":
            return files
        val = self.validation_files(scenario)
        return [i for i in files if (i in val) == (split == "val")]

    def prediction_split_file(self, scenario: str, split: str) -> Path | None:
        """The v1.2 prediction-split CSV of ``scenario`` for ``train``/``val``, if present."""
        p = self.root / split / f"{scenario}_{split}.csv"
        return p if p.is_file() else None


def _optional_file(p: Path, what: str) -> Path | None:
    """``p`` if it is a readable regular file, None if nothing is there; a folder, a
    pipe or device, a dangling link or a link loop in its place is an error (never
    "none")."""
    if p.is_symlink() and not p.exists():
        raise DataError(f"{p} should be the {what} file but is a link to nothing "
                        "(dangling, or a loop)")
    if p.exists() and not p.is_file():
        raise DataError(f"{p} should be the {what} file but is not a regular file")
    if p.exists() and not os.access(p, os.R_OK):
        raise DataError(f"{p}: the {what} file cannot be read (no permission)")
    return p if p.exists() else None


def parse_file_list(text: str) -> list[int]:
    """Parses a ``--files`` value such as ``0,3,5-7`` into sorted unique indices."""
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise DataError(f"bad file list {text!r}: expected numbers like 0,3,5-7")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) else a
        if b < a:
            raise DataError(f"bad file range {part!r} in {text!r}")
        if b > MAX_FILE_INDEX:
            raise DataError(f"bad file list {text!r}: file indices are at most "
                            f"{MAX_FILE_INDEX:,}")
        out.update(range(a, b + 1))
    return sorted(out)


def format_file_list(indices) -> str:
    """``[0, 1, 2, 5]`` -> ``'000-002, 005'``."""
    runs: list[list[int]] = []
    for i in sorted(indices):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ", ".join(f"{a:03d}" if a == b else f"{a:03d}-{b:03d}" for a, b in runs) or "none"
