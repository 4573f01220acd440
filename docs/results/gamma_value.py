"""What a courtesy could buy the game's joint modes, and what the pair's past tells of it
(issue 28's gamma criterion).

Usage (from the repository root)::

    .venv/bin/python docs/results/gamma_value.py DATA_ROOT SCENARIO SPLIT PAIRS

For the first ``PAIRS`` crossing and merging pairs of ``SPLIT`` (round-robin over its
files, as the experiments pick them), the game's joint prediction
(:func:`planner.joint.joint_modes`) is scored by minJointFDE6 against the recorded
futures:

* ``fixed``: every pair at one gamma pair (leader, follower) of the grid 0, 0.25, ..,
  1, the same for all pairs;
* ``oracle_minus_05``: per pair the grid's best gamma pair chosen *with the recorded
  future* (a bound on what any courtesy could buy in this design, not a predictor; the
  best of 25 variants also gains by chance), minus gamma 0.5 for both;
* ``inferred``: the courtesy posterior from the pair's past
  (:func:`planner.joint.courtesy.courtesy_posterior`) with the past read at 0.5 s and
  1 s before the start frame (the shipped design) or at 1, 2 and 3 s, its mean (the
  shipped estimate) or its mode, each minus gamma 0.5 for both (paired).

Prints one JSON document; means with 95% intervals over the pairs. :func:`scenes` and
:func:`grid_fde` serve ``gamma_plans.py`` and ``gamma_learned.py`` beside it too.
"""

import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

GRID = (0.0, 0.25, 0.5, 0.75, 1.0)
LAGS = {"past_0.5_1s": (5, 10), "past_1_2_3s": (10, 20, 30)}  # frames before t_0
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def scenes(root: str, scenario: str, split: str, n: int):
    """``(pair, file data, scene)`` of the first ``n`` crossing and merging pairs of
    ``split``, round-robin over its files (the experiments' pick)."""
    from data.scene import build_scene
    from phmcts.wiring import sources
    from phmcts.wiring.pairs import pair_from_json, select_pairs
    for pj in select_pairs(root, scenario, split, n, mining=sources.mining_of("cross,merge")):
        pair = pair_from_json(pj)
        fd = sources.load_file(root, scenario, pair.file)
        yield pair, fd, build_scene(fd.tracks, pair, fd.road_map)


def grid_fde(w, gammas) -> float:
    """minJointFDE6 of the game's joint modes of the window ``w`` at ``gammas``."""
    from phmcts.wiring import joint_eval as je
    return je.scores(w, je.joint_of(w, "game", tuple(map(float, gammas))))["minJointFDE6"]


def main(root: str, scenario: str, split: str, n: int) -> None:
    from phmcts.wiring import joint_eval as je
    from phmcts.experiments.common import mean_ci
    from planner.game.config import PlannerConfig
    from planner.joint.courtesy import courtesy_posterior

    grid = list(itertools.product(GRID, GRID))
    fixed, inferred = [], {f"{v}_{e}": [] for v in LAGS for e in ("mean", "mode")}
    t0 = time.perf_counter()
    for _, fd, scene in scenes(root, scenario, split, n):
        w = je.pair_window(fd, scene)
        if w is None:
            continue
        row = [grid_fde(w, g) for g in grid]
        fixed.append(row)
        base = row[grid.index((0.5, 0.5))]
        for v, lags in LAGS.items():
            post, mean = courtesy_posterior(je.past_windows(fd, scene, lags=lags),
                                            PlannerConfig())
            a, b = np.unravel_index(np.argmax(post), post.shape)
            inferred[f"{v}_mean"].append((grid_fde(w, mean) - base, *mean))
            inferred[f"{v}_mode"].append((grid_fde(w, (GRID[a], GRID[b])) - base, GRID[a], GRID[b]))
    f = np.array(fixed)
    base = f[:, grid.index((0.5, 0.5))]
    doc = {"scenario": scenario, "split": split, "windows": len(f),
           "fixed": {f"{gl}/{gf}": mean_ci(f[:, k]) for k, (gl, gf) in enumerate(grid)},
           "oracle_minus_05": mean_ci(f.min(1) - base),
           "inferred_minus_05": {k: {"minJointFDE6": mean_ci(np.array(r)[:, 0]),
                                     "gamma_sd": np.array(r)[:, 1:].std(0).round(3).tolist()}
                                 for k, r in inferred.items()},
           "wall_s": round(time.perf_counter() - t0, 1)}
    print(json.dumps(doc))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]))
