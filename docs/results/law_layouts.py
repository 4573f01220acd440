"""The learned law against the search law on every layout (issue 44, item 5): one table
from the ``evaluate-law --json`` outputs of a run per layout.

    python docs/results/law_layouts.py DIR TAG [TRAINED]   # reads DIR/TAG_<scenario>.json

(``TRAINED``: a comma list of the layouts the law was trained on; by default the
multi-layout law's eight.)

Columns: nats per observation at the truth of the learned law, the search law and the
reference (8 searches a gamma), the learned law minus the search law paired over loops
(mean ± 95%), and the KL to the reference of the two laws. A layout's role: trained on
(its other files), held out (a layout never trained on) or unseen (a real layout never
trained on).
"""

import json
import sys
from pathlib import Path

TRAINED = ("DR_USA_Roundabout_FT", "DR_USA_Intersection_MA", "SYN_Roundabout_R14_A3",
           "SYN_Roundabout_R30_A5", "SYN_Roundabout_R24_A4S", "SYN_Junction_X90",
           "SYN_Junction_X60", "SYN_Junction_M90")
ORDER = ("DR_USA_Roundabout_FT", "DR_USA_Intersection_MA", "DR_USA_Roundabout_EP",
         "DR_USA_Intersection_EP0", "SYN_Roundabout_R20_A4", "SYN_Junction_X120") + TRAINED[2:]


def role(name: str, trained=TRAINED) -> str:
    if name in trained:
        return "trained (validation files)"
    return "held out (synthetic)" if name.startswith("SYN_") else "unseen (real)"


def main(folder: str, tag: str, trained: str | None = None) -> None:
    trained = tuple(trained.split(",")) if trained else TRAINED
    rows = ["| layout | role | states | learned | search | reference | learned - search "
            "| KL learned / search |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in ORDER:
        f = Path(folder) / f"{tag}_{name}.json"
        if not f.exists() or not f.stat().st_size:  # (not run, or cut short)
            continue
        d = json.loads(f.read_text())
        laws, diff = d["laws"], d["learned_minus_search"]["nats_per_observation"]
        sig = " *" if abs(diff["mean"]) > diff["ci95"] else ""
        rows.append(f"| {name} | {role(name, trained)} | {d['states']} | "
                    f"{laws['learned']['nats_per_observation']:.3f} | "
                    f"{laws['search']['nats_per_observation']:.3f} | "
                    f"{laws['reference']['nats_per_observation']:.3f} | "
                    f"{diff['mean']:+.3f} ± {diff['ci95']:.3f}{sig} | "
                    f"{laws['learned']['kl_to_reference']:.2f} / "
                    f"{laws['search']['kl_to_reference']:.2f} |")
    print("\n".join(rows))
    print("\n(* the interval excludes 0)")


if __name__ == "__main__":
    main(*sys.argv[1:4])
