"""The game-tree planner (no torch): search, rewards, safety, inference, simulation.

numba caches compiled functions on disk, but it only checks the source file of the
function being cached, not the modules it calls; after an edit to ``dynamics.py`` a
stale compiled ``tree.run`` could be loaded. So the cache lives in a folder named after a
hash of this package's sources (under ``$PHMCTS_CACHE``, default ``~/.cache/phmcts``):
any change to any planner module gives a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path


def _cache_dir() -> Path:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for f in sorted(here.glob("*.py")):
        digest.update(f.name.encode() + f.read_bytes())
    root = Path(os.environ.get("PHMCTS_CACHE", Path.home() / ".cache" / "phmcts"))
    return root / f"numba-{digest.hexdigest()[:12]}"


def _configure_numba_cache() -> None:
    """Points numba's cache at :func:`_cache_dir` without importing numba (so that
    ``import planner.config`` stays light): through ``NUMBA_CACHE_DIR`` if numba is not
    loaded yet, else its config."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return  # the user chose (or a parent process did, with the same folder)
    path = _cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # numba falls back to __pycache__
    if "numba" in sys.modules:
        sys.modules["numba"].config.CACHE_DIR = str(path)
    else:
        os.environ["NUMBA_CACHE_DIR"] = str(path)


_configure_numba_cache()
