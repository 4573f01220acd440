"""A second design for issue 28's gamma: the game's own joint plan at a candidate gamma
pair as the joint future, the pair picked from the past.

Usage (from the repository root)::

    .venv/bin/python docs/results/gamma_plans.py DATA_ROOT SCENARIO SPLIT PAIRS

For the first ``PAIRS`` crossing and merging pairs of ``SPLIT``, PH-MCTS (learned
heuristic, 30,000 iterations, seed 0) plans the pair at every gamma pair of the grid
0, 0.5, 1 (leader, follower): at the start frame, and 1 s before it from what was
recorded then. Scored: both drivers' final displacement at 2.5 s (the plan's last
step; mean of the two) of the start frame's plan against the recorded futures:

* ``fixed``: each gamma pair for every pair;
* ``oracle_minus_05``: per pair the best gamma pair chosen with the recorded future (a
  bound, not a predictor), minus 0.5 / 0.5;
* ``past_pick_minus_05``: the gamma pair whose plan made 1 s before the start frame came
  nearest (mean of both drivers) to where the two were at the start frame (known then),
  minus 0.5 / 0.5; ``past_pick_counts``: how often each gamma pair was picked.

Prints one JSON document; means with 95% intervals over the pairs.
"""

import dataclasses
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

GRID = (0.0, 0.5, 1.0)
LAG = 10  # frames: 1 s
ITERATIONS = 30_000


def main(root: str, scenario: str, split: str, n: int) -> None:
    from data.errors import DataError
    from data.scene import build_scene
    from gamma_value import scenes
    from phmcts.wiring import planning
    from phmcts.experiments.common import mean_ci

    def planned(fd, scene, gammas):
        cfg = planning.planner_config((scene.ego, scene.opponent))
        res = planning.plan_scene(fd, scene, cfg, "ph-mcts", "learned", ITERATIONS, 0,
                                  np.random.default_rng(0), gammas=gammas).result
        return (res.ego_xy, res.opponent_xy), cfg

    grid = list(itertools.product(GRID, GRID))
    rows = []
    t0 = time.perf_counter()
    for pair, fd, scene in scenes(root, scenario, split, n):
        try:
            past = build_scene(fd.tracks, dataclasses.replace(pair, frame=pair.frame - LAG),
                               fd.road_map)
        except DataError:
            continue
        drivers = (scene.ego, scene.opponent)
        now = [a.track.xy[a.start] for a in drivers]
        _, cfg = planned(fd, scene, (0.5, 0.5))
        k = int(round(cfg.dt / scene.dt))
        gt = [a.future[k - 1::k][:cfg.horizon] for a in drivers]
        if any(len(x) < cfg.horizon for x in gt):
            continue
        fde, miss = [], []
        for g in grid:
            xy, _ = planned(fd, scene, g)
            fde.append(np.mean([np.hypot(*(xy[i][-1] - gt[i][-1])) for i in range(2)]))
            pxy, _ = planned(fd, past, g)  # its step 2: 1 s on, the start frame
            miss.append(np.mean([np.hypot(*(pxy[i][2] - now[i])) for i in range(2)]))
        rows.append((fde, miss))
    f, m = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    base = f[:, grid.index((0.5, 0.5))]
    pick = m.argmin(1)
    print(json.dumps({
        "scenario": scenario, "split": split, "windows": len(f),
        "fixed": {f"{a}/{b}": mean_ci(f[:, i]) for i, (a, b) in enumerate(grid)},
        "oracle_minus_05": mean_ci(f.min(1) - base),
        "past_pick_minus_05": mean_ci(f[np.arange(len(f)), pick] - base),
        "past_pick_counts": {f"{a}/{b}": int((pick == i).sum())
                             for i, (a, b) in enumerate(grid)},
        "wall_s": round(time.perf_counter() - t0, 1)}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]))
