"""The game-tree planner (no torch), in rooms by role:

* :mod:`planner.game`: the game itself: configuration, motion, safety constraints,
  traffic, the compiled game arrays and confidence ranges (pair and M agents), and
  whether a scene holds a game at all;
* :mod:`planner.search`: the tree, the search (the paper's Algorithms 1-2), roll-out and
  reward, the search's generator, plan extraction and the planning methods (PH-MCTS,
  general MCTS, IBR; pair and M agents);
* :mod:`planner.values`: a plan's value in the game, against the opponent's exact best
  response (pair) or best-responding followers (M agents);
* :mod:`planner.inference`: the courtesy inference (Algorithm 3), its sources of the
  opponent's law (one interface: a search at the estimate, one per candidate, the
  learned law) and the opponent's law as plain arrays;
* :mod:`planner.loop`: the closed loops (one skeleton for the pair and M agents), their
  recorder, outcome, result and traffic;
* :mod:`planner.viz`: plots (headless; they take an ``ax``).

Each room names its public API in its ``__init__`` (read lazily: importing a room
loads only what is used, so ``import planner.game.config`` stays light).

numba caches compiled functions on disk, but it only checks the source file of the
function being cached, not the modules it calls; after an edit to ``dynamics.py`` a
stale compiled ``tree.run`` could be loaded. So the cache lives in a folder named after a
hash of this package's sources and of the ``data`` package's, whose constants the
kernels compile in (the stop rule's, :mod:`data.rules`), under ``$PHMCTS_CACHE``,
default ``~/.cache/phmcts``: any change to either gives a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path


def _cache_dir() -> Path:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for f in sorted([*here.rglob("*.py"), *(here.parent / "data").rglob("*.py")]):
        digest.update(str(f.relative_to(here.parent)).encode() + f.read_bytes())
    root = Path(os.environ.get("PHMCTS_CACHE", Path.home() / ".cache" / "phmcts"))
    return root / f"numba-{digest.hexdigest()[:12]}"


def _configure_numba_cache() -> None:
    """Points numba's cache at :func:`_cache_dir` without importing numba (so that
    ``import planner.game.config`` stays light): through ``NUMBA_CACHE_DIR`` if numba is not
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


def _lazy_api(package: str, api: dict[str, str]):
    """``(__getattr__, __all__)`` for a room: ``api`` maps each public name to the
    module of ``package`` that defines it, imported on first use (PEP 562)."""
    from importlib import import_module

    def __getattr__(name: str):
        if name in api:
            return getattr(import_module(f"{package}.{api[name]}"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    return __getattr__, sorted(api)


_configure_numba_cache()
