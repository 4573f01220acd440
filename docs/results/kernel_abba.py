"""The one kernel's M = 2 search against the pair kernel of b71ac2c, in one process.

Usage (from the repository root, after ``git worktree add /tmp/prev b71ac2c``, or a
later commit's worktree: e8366e1, the one game before the turns' speed limit)::

    .venv/bin/python docs/results/kernel_abba.py /tmp/prev [ROUNDS] [--fresh-old]
        [--lateral-accel=A] [--align-loops=N]

(``--lateral-accel=inf``: the new kernel's game without the turns' limit, the old
kernels' game; ``--align-loops=N``: LLVM aligns both kernels' loops to N bytes, to be
measured with ``--fresh-old`` and a fresh ``PHMCTS_CACHE``, so that both compile.)

Copies ``/tmp/prev/planner`` to ``/tmp/prev-as-oldplanner/oldplanner`` (so both import
side by side; ``--fresh-old``: to a new temporary folder, so the old kernel compiles in
this process instead of loading from numba's cache), builds ``phmcts bench``'s problem (synthetic scene seed 0, K = 6 noisy
GT) for both, and times 30,000-iteration searches in ABBA order (old, new, new, old,
then new, old, old, new, ...), ROUNDS rounds (default 60) after one warm-up each:
prints each kernel's median wall time and iterations/s, and the ratio old / new of the
medians (wall and CPU time). Both kernels load from the same numba cache folder; a
first run after an edit compiles them, which moves where their code lies in memory
(docs/results/README.md, *One game of M agents*).
"""

import shutil
import sys
from dataclasses import replace
import tempfile
import time
from pathlib import Path

import numpy as np


def _old_package(checkout: Path, fresh: bool) -> Path:
    """The folder holding ``oldplanner``: a new one with ``fresh`` (numba keys its cache
    by the source's path, so the old kernel compiles in this process), else one kept
    beside the checkout (its compiled code loads from the cache, as the new one's)."""
    root = Path(tempfile.mkdtemp(prefix="pair-kernel-")) if fresh else \
        checkout.parent / (checkout.name + "-as-oldplanner")
    if not (root / "oldplanner").is_dir():
        shutil.copytree(checkout / "planner", root / "oldplanner")
    return root


def main(checkout: str, rounds: int = 60, fresh: bool = False, n: int = 30_000,
         lateral_accel: float | None = None) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    sys.path.insert(0, str(_old_package(Path(checkout).resolve(), fresh)))
    import oldplanner.game.game as old_game_mod
    from oldplanner.search.search import search as old_search
    from phmcts.commands.plan_cmds import bench_problem
    from planner.game.game import game_arrays
    from planner.search.search import search

    ego, opp, cfg, ranges, obs, t0 = bench_problem(0)
    if lateral_accel is not None:  # the new kernel's game with another turns' limit
        cfg = replace(cfg, lateral_accel_mps2=lateral_accel)
    g = game_arrays([ego, opp], cfg, obs, t0)
    if hasattr(old_game_mod, "Ranges"):  # the pair kernel (b71ac2c)
        OldRanges = old_game_mod.Ranges
        go = old_game_mod.game_arrays(ego, opp, cfg, obs, t0)
    else:  # a commit of the one game of M agents (its ranges in their own module)
        from oldplanner.game.ranges import Ranges as OldRanges
        go = old_game_mod.game_arrays([ego, opp], cfg, obs, t0)
    ro = OldRanges(ranges.mean, ranges.inv, ranges.probs, ranges.space, ranges.agent)
    runs = {"new": lambda s: search(g, ranges, cfg, n, s),
            "old": lambda s: old_search(go, ro, cfg, n, s)}
    for run in runs.values():
        run(0)
    wall, cpu = {k: [] for k in runs}, {k: [] for k in runs}
    for r in range(rounds):
        for k in ("old", "new", "new", "old") if r % 2 == 0 else ("new", "old", "old", "new"):
            w, c = time.perf_counter(), time.process_time()
            runs[k](r)
            wall[k].append(time.perf_counter() - w)
            cpu[k].append(time.process_time() - c)
    for k in runs:
        print(f"{k}: median {np.median(wall[k]) * 1e3:.1f} ms, "
              f"{n / np.median(wall[k]):,.0f} iterations/s")
    print(f"old / new: wall {np.median(wall['old']) / np.median(wall['new']):.3f}, "
          f"cpu {np.median(cpu['old']) / np.median(cpu['new']):.3f}")


if __name__ == "__main__":
    flags = [a for a in sys.argv[1:] if a.startswith("--")]
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    for f in flags:  # LLVM's loop alignment for both kernels (before anything compiles)
        if f.startswith("--align-loops="):
            import llvmlite.binding as ll
            ll.set_option("", "-align-loops=" + f.split("=", 1)[1])
    lat = [float(f.split("=", 1)[1]) for f in flags if f.startswith("--lateral-accel=")]
    main(args[0], *(int(a) for a in args[1:2]), fresh="--fresh-old" in flags,
         lateral_accel=lat[0] if lat else None)
