"""How hard recorded drivers take their turns: the lateral acceleration ``v^2 |kappa|``
of every moving sample (speed > 1 m/s) of every vehicle in each scenario's training
files (all files where a scenario has no training split), ``kappa`` the curvature of the
vehicle's own path (:func:`data.refpath.path_from_positions`,
:meth:`data.refpath.ReferencePath.curvature`: the estimator the game's speed envelope
uses) at the sample, with the share of samples within the game's bound
(:data:`planner.game.config.LATERAL_ACCEL_MPS2`).

    python docs/results/lateral_accel.py --data-root ../shared/data/interaction [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from data.dataset import Dataset
from data.errors import DataError
from data.refpath import path_from_positions
from data.tracks import load_tracks
from planner.game.config import LATERAL_ACCEL_MPS2

PERCENTILES = (50, 90, 99, 99.9)


def lateral_accelerations(tracks) -> np.ndarray:
    """``[k]`` m/s^2 of the moving samples of every vehicle in a track table."""
    out = []
    for tr in tracks.tracks():
        v = np.hypot(tr.vxy[:, 0], tr.vxy[:, 1])
        if len(v) < 10 or np.ptp(tr.xy, axis=0).sum() < 5.0:
            continue
        try:
            path = path_from_positions(tr.xy)
        except DataError:
            continue
        s, _ = path.project(tr.xy)
        moving = v > 1.0
        out.append(v[moving] ** 2 * np.abs(path.curvature(s[moving])))
    return np.concatenate(out) if out else np.zeros(0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data-root", required=True)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    ds = Dataset.open(args.data_root)
    rows = {}
    for scenario in ds.scenarios():
        files = ds.split_files(scenario, "train") or ds.split_files(scenario, "all")
        a = np.concatenate([lateral_accelerations(load_tracks(ds.track_file(scenario, f)))
                            for f in files])
        rows[scenario] = {"files": len(files), "samples": int(len(a)),
                          **{f"p{p:g}": round(float(np.percentile(a, p)), 2)
                             for p in PERCENTILES},
                          "within_bound": round(float(np.mean(a <= LATERAL_ACCEL_MPS2)), 4)}
    if args.json:
        print(json.dumps(rows))
        return
    print("| scenario | files | moving samples | " +
          " | ".join(f"p{p:g} [m/s^2]" for p in PERCENTILES) +
          f" | within {LATERAL_ACCEL_MPS2:g} m/s^2 |")
    print("| --- " * (4 + len(PERCENTILES)) + "|")
    for name, r in rows.items():
        print(f"| {name} | {r['files']} | {r['samples']:,} | " +
              " | ".join(f"{r[f'p{p:g}']:.2f}" for p in PERCENTILES) +
              f" | {100 * r['within_bound']:.2f}% |")


if __name__ == "__main__":
    main()
