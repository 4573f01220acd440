"""Error types of the data layer.

Every problem with user-supplied input (a track file, a map, a dataset folder, a bad
argument) is raised as a :class:`DataError`, whose message is one line naming what is
wrong and where. The CLI turns these into exit code 2 without a traceback.
"""

from __future__ import annotations

import math
import numbers


class DataError(ValueError):
    """Bad input: a missing file, a malformed CSV, an unknown scenario, a bad value."""


class TrackFormatError(DataError):
    """A track CSV violates the format; the message names file, line and column."""

    def __init__(self, path: str, message: str, line: int | None = None,
                 column: str | None = None) -> None:
        where = str(path)
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column '{column}'"
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.line = line
        self.column = column


class MapError(DataError):
    """A Lanelet2 map that cannot be loaded or has no usable lanelets."""


def require_positive(cfg, names, error: type[ValueError] = DataError) -> None:
    """Raises ``error`` naming the first of the config's fields ``names`` that is not a
    finite number above 0 (``DataError`` where the config is built from outside input,
    ``ValueError`` for an internal one)."""
    for name in names:
        value = getattr(cfg, name)
        if not (isinstance(value, numbers.Real) and not isinstance(value, bool)
                and math.isfinite(value) and value > 0):
            raise error(f"{type(cfg).__name__}.{name} must be positive, got {value!r}")
