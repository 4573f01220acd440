"""The ego against recorded humans, with and without its executor's jerk limit: one line
per run of ``experiment inference-value --opponent-driver log`` (issue 44).

    python docs/results/executor_table.py RUN [RUN ...]

Per run (its ``results.json``): the loops; the ego's at-fault contacts and its contacts
with the human; the median over loops of the ego's largest |jerk| and |a| (of its
achieved speeds) against the replaced human's (from the recording); and the median
time to clear of the ``infer`` loops per role, ego against human
(``inference_gap.clearing``: a loop that never cleared counts as after every one that
did).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from inference_gap import clearing  # (this folder's: the times to clear, per role)


def line(run: Path) -> str:
    doc = json.loads((run / "results.json").read_text())
    recs = doc["records"]
    med = {k: float(np.median([r[k] for r in recs])) for k in ("ego_max_abs_jerk",
                                                                "ego_max_abs_accel")}
    hum = {k: float(np.median([r["replaced"][k] for r in recs])) for k in ("max_abs_jerk",
                                                                           "max_abs_accel")}
    out = [f"{run.name}: loops {len(recs)}, at fault {sum(r['at_fault'] for r in recs)}, "
           f"contacts with the human {sum(r['opponent_collisions'] for r in recs)}, "
           f"jerk {med['ego_max_abs_jerk']:.1f} / {hum['max_abs_jerk']:.1f}, "
           f"accel {med['ego_max_abs_accel']:.2f} / {hum['max_abs_accel']:.2f}"]
    for role, c in clearing(doc).items():
        out.append(f"clear {role} {c['ego_median_s']:.2f} / {c['human_median_s']:.2f}")
    return ", ".join(out)


def main(argv=None) -> int:
    runs = (argv if argv is not None else sys.argv[1:])
    if not runs:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    for run in runs:
        print(line(Path(run)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
