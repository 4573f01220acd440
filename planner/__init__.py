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
from pathlib import Path


def _cache_dir() -> Path:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for f in sorted(here.glob("*.py")):
        digest.update(f.name.encode() + f.read_bytes())
    root = Path(os.environ.get("PHMCTS_CACHE", Path.home() / ".cache" / "phmcts"))
    return root / f"numba-{digest.hexdigest()[:12]}"


def _configure_numba_cache() -> None:
    import numba
    if os.environ.get("NUMBA_CACHE_DIR"):
        return  # the user chose
    path = _cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # numba falls back to __pycache__
    numba.config.CACHE_DIR = str(path)


_configure_numba_cache()
