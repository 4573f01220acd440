"""The recorded drivers' longitudinal acceleration and jerk, the bound issue 44 sets the
ego's comfort against (its 99th percentile over every 0.1 s step of every vehicle).

    python docs/results/recorded_comfort.py --data-root DIR [--split all|train|val]
        SCENARIO [SCENARIO ...]

With several scenarios it also prints their steps pooled (``pooled``).

Acceleration: the change of the recorded speed (``hypot(vx, vy)``) over one 0.1 s frame;
jerk: the change of that over one frame; both along each track, per file.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from data.dataset import Dataset
from data.tracks import FRAME_DT, load_tracks


def steps(table) -> tuple[np.ndarray, np.ndarray]:
    """``(|a| [k], |jerk| [k])`` over every frame of every track of ``table``."""
    a_all, j_all = [], []
    for t in table.tracks():
        v = t.speed
        if len(v) < 3:
            continue
        a = np.diff(v) / FRAME_DT
        a_all.append(np.abs(a))
        j_all.append(np.abs(np.diff(a) / FRAME_DT))
    return np.concatenate(a_all), np.concatenate(j_all)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", required=True)
    ap.add_argument("--split", default="all", choices=("all", "train", "val"))
    ap.add_argument("scenarios", nargs="+")
    a = ap.parse_args(argv)
    ds = Dataset.open(a.data_root)
    pooled = []
    for name in a.scenarios:
        files = ds.track_files(name)
        acc, jerk = zip(*(steps(load_tracks(files[i])) for i in ds.split_files(name, a.split)))
        pooled.append((np.concatenate(acc), np.concatenate(jerk)))
        _line(f"{name} ({a.split})", *pooled[-1])
    if len(pooled) > 1:
        _line(f"pooled ({a.split})", *(np.concatenate(x) for x in zip(*pooled)))
    return 0


def _line(name: str, acc: np.ndarray, jerk: np.ndarray) -> None:
    print(f"{name}: {len(acc):,} steps; |a| p99 {np.percentile(acc, 99):.2f} m/s^2 "
          f"(max {acc.max():.2f}), |jerk| p99 {np.percentile(jerk, 99):.2f} m/s^3 "
          f"(max {jerk.max():.2f})")


if __name__ == "__main__":
    sys.exit(main())
