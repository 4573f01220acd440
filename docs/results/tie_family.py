"""A family of synthetic ties for `experiment inference-value` (issue 44, item 6).

Writes a dataset in the release layout (``SYN_Roundabout``, the project's own synthetic
roundabout, nothing of INTERACTION) whose files are the synthetic merge with the
entering car generated ``gap`` seconds behind the circulating one, for each gap of
``--gaps`` and each of ``--seeds`` generator seeds (the speeds drawn as in
:class:`data.synthetic.SyntheticConfig`). Gaps near 0.5-1.0 s put the two within a few
tenths of a second of each other at the merge by free drive: the starts nearer a tie
than the real contested ones, where whoever believes the other will yield goes.

    python docs/results/tie_family.py OUT [--seeds 8] [--gaps 0.6,0.8,1.0,1.2]
    phmcts experiment inference-value --data-root OUT --scenario SYN_Roundabout \\
        --split all --pairs 32 --seeds 1 --draws 0 --gamma-pairs 0/0,0/1,1/0,1/1 ...
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from data.synthetic import NAME, SyntheticConfig, generate


def write(out: Path, seeds: int, gaps: list[float], styles=("yield",)) -> int:
    """The files, and ``styles.json``: each file's entering style, its gap and seed."""
    tracks = out / "recorded_trackfiles" / NAME
    tracks.mkdir(parents=True, exist_ok=True)
    k, manifest = 0, []
    with tempfile.TemporaryDirectory() as tmp:
        for style, gap, seed in ((st, g, sd) for st in styles for g in gaps
                                 for sd in range(seeds)):
            scene = generate(np.random.default_rng([seed, int(round(gap * 1000))]),
                             SyntheticConfig(gap_s=(gap, gap), entering_style=style))
            manifest.append({"file": k, "style": style, "gap_s": gap, "seed": seed})
            csv = scene.write(Path(tmp) / f"{k}")
            shutil.copy(csv, tracks / f"vehicle_tracks_{k:03d}.csv")
            if k == 0:
                (out / "maps").mkdir(exist_ok=True)
                shutil.copy(Path(tmp) / "0" / "maps" / f"{NAME}.osm", out / "maps")
            k += 1
    (out / "styles.json").write_text(json.dumps(manifest))
    listed = "".join(f"{NAME}\nvehicle_tracks_{i:03d}\n" for i in range(k))
    (out / "recorded_trackfiles" / "validation-set-list_INTERACTION-dataset_v1.txt"
     ).write_text(listed)
    return k


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--gaps", default="0.6,0.8,1.0,1.2")
    ap.add_argument("--styles", default="yield", help="yield, go or yield,go (the entering "
                    "car yields, or takes the gap: data.synthetic.ENTERING_STYLES)")
    a = ap.parse_args(argv)
    n = write(Path(a.out), a.seeds, [float(g) for g in a.gaps.split(",")],
              tuple(a.styles.split(",")))
    print(f"wrote {n} synthetic files to {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
