"""Checks on where a command will write, made before any work starts.

A command that would fail only at its end (a plot's unknown format, an output path that
is a folder, a folder under a file, a folder it may not write) fails at its start
instead, with one line naming the path, and leaves nothing behind.
"""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path

from .errors import DataError

FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def write_atomic(path: str | os.PathLike, write) -> Path:
    """Writes ``path`` through ``write(tmp)`` into a temporary file of the same suffix in
    the same folder, then renames it: a crash or a failed write never leaves a truncated
    ``path``, and the temporary file is removed either way."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        tmp.replace(path)
    except OSError as e:  # (named by the file asked for, not the temporary one)
        raise OSError(e.errno, e.strerror or str(e), str(path)) from None
    finally:
        tmp.unlink(missing_ok=True)
    return path


@contextmanager
def made_folder(path: str | os.PathLike):
    """``with made_folder(p) as folder:`` the output folder ``p``, made if absent; if the
    block fails, a folder it made is removed with everything written into it (a folder
    that was there before is left, with only what the failed block wrote)."""
    p = Path(path)
    made = not p.exists()
    p.mkdir(parents=True, exist_ok=True)
    try:
        yield p
    except BaseException:
        if made:
            shutil.rmtree(p, ignore_errors=True)
        raise


def write_text(path: str | os.PathLike, text: str) -> Path:
    """:func:`write_atomic` of a UTF-8 text."""
    return write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _writable_parent(path: Path) -> None:
    """The nearest existing ancestor of ``path`` must be a folder this user may write."""
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise DataError(f"{path}: {parent} is a file, not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise DataError(f"{path}: no permission to write in {parent}")
            return


MAX_NAME_BYTES = 255  # a file name's bound on the file systems here (NAME_MAX)


def check_file(path: str | os.PathLike, suffixes=FIGURE_SUFFIXES, what: str = "file") -> Path:
    """An output file: one of ``suffixes``, not a folder, in a folder that can be made."""
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise DataError(f"{p}: expected a {' or '.join(suffixes)} {what}"
                        + (f", not {p.suffix}" if p.suffix else ""))
    if len(os.fsencode(p.name)) > MAX_NAME_BYTES - 16:  # room for a temporary's suffix
        raise DataError(f"{p.name[:40]}...: a {what} name is at most "
                        f"{MAX_NAME_BYTES - 16} bytes")
    if p.is_dir():
        raise DataError(f"{p} is a folder; give a {what} name")
    _writable_parent(p)
    return p


def check_folder(path: str | os.PathLike) -> Path:
    """An output folder: absent (it will be made) or a folder, under folders."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise DataError(f"{p} exists and is not a folder")
    if p.is_dir() and not os.access(p, os.W_OK | os.X_OK):
        raise DataError(f"{p}: no permission to write there")
    if not p.exists():
        _writable_parent(p)
    return p
