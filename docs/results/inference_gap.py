"""Where does the belief matter? The fixed-to-oracle gap start by start (issue 44, item 6).

Reads the ``results.json`` of ``phmcts experiment inference-value`` runs (modes infer,
oracle and fixed on the same seeds) and writes, per run, ``gap_map.png`` (the gap in the
ego's realised reward over the gamma pair, and over the start's free-drive gap) and
prints, per start (a contested pair), the paired oracle - fixed gap over its gamma pairs
(mean ± 95%); a start *has a gap* when that interval excludes 0. The share of starts with
a gap is given with its Wilson 95% interval, and per gamma pair the same test over the
starts.

    python docs/results/inference_gap.py RUN_DIR [RUN_DIR ...] [--out DIR] [--json]
    python docs/results/inference_gap.py BUILT_RUN --styles DATA/styles.json
    python docs/results/inference_gap.py LOG_RUN [LOG_RUN ...] --clear

One seed per (start, gamma pair): a start's interval is over its gamma pairs, so a start
whose gap has one sign for some pairs and the other for others shows none.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from phmcts.experiments.common import mean_ci  # (None counts as missing)

METRICS = ("ego_realised_reward", "welfare")


def wilson(k: int, n: int) -> tuple[float, float]:
    if n == 0:
        return math.nan, math.nan
    p, z = k / n, 1.96
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, c - h), min(1.0, c + h)


def gaps(records: list[dict], a: str = "oracle", b: str = "fixed") -> list[dict]:
    """One row per (start, seed, gamma pair): the gamma pair, the start's free-drive gap
    and ``a - b`` of each metric."""
    key = lambda r: (r["pair_index"], r["seed"], r.get("role", "leader"), r["group"],
                     r["draw"])  # noqa: E731
    by = {(key(r), r["mode"]): r for r in records}
    rows = []
    for (k, mode), r in by.items():
        if mode != a or (k, b) not in by:
            continue
        o = by[(k, b)]
        rows.append({"pair_index": k[0], "group": k[3], "gamma_ego": r["gamma_ego"],
                     "gamma_opponent": r["gamma_opponent"], "free_gap_s": r["free_gap_s"],
                     "same_first": r["first_through"] == o["first_through"],
                     **{m: r[m] - o[m] for m in METRICS}})
    return rows


def per_start(rows: list[dict]) -> list[dict]:
    out = []
    for i in sorted({r["pair_index"] for r in rows}):
        mine = [r for r in rows if r["pair_index"] == i]
        cells = {m: mean_ci([r[m] for r in mine]) for m in METRICS}
        out.append({"pair_index": i, "free_gap_s": mine[0]["free_gap_s"], "loops": len(mine),
                    "order_changed": sum(not r["same_first"] for r in mine), **cells,
                    "has_gap": {m: bool(c["n"] > 1 and abs(c["mean"]) > c["ci95"])
                                for m, c in cells.items()}})
    return out


def plot(rows: list[dict], title: str, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4.3))
    g = np.array([r["ego_realised_reward"] for r in rows])
    lim = max(1e-6, float(np.abs(g).max()))
    sc = a0.scatter([r["gamma_opponent"] for r in rows], [r["gamma_ego"] for r in rows], c=g,
                    cmap="coolwarm", vmin=-lim, vmax=lim, s=28, edgecolor="k", lw=0.3)
    fig.colorbar(sc, ax=a0, label="oracle - fixed: ego's realised reward")
    a0.set_xlabel("true gamma of the opponent")
    a0.set_ylabel("gamma of the ego")
    a0.set_title("per loop, over the gamma pair", fontsize=9)
    a1.axhline(0, color="k", lw=0.8)
    for m, c in (("ego_realised_reward", "tab:blue"), ("welfare", "tab:green")):
        a1.scatter([r["free_gap_s"] for r in rows], [r[m] for r in rows], s=14, alpha=0.6,
                   color=c, label=f"oracle - fixed: {m}")
    a1.set_xlabel("the start's free-drive gap [s] (< 0: the opponent first)")
    a1.set_ylabel("gap (reward units)")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary(doc: dict) -> dict:
    rows = gaps(doc["records"])
    starts = per_start(rows)
    out = {"scenario": doc["settings"]["scenario"], "loops": len(rows), "starts": len(starts)}
    for m in METRICS:
        k = sum(s["has_gap"][m] for s in starts)
        out[f"starts_with_gap_{m}"] = {"k": k, "n": len(starts),
                                       "wilson95": list(wilson(k, len(starts)))}
    out["order_changed_loops"] = sum(not r["same_first"] for r in rows)
    pairs = sorted({(r["gamma_ego"], r["gamma_opponent"]) for r in rows
                    if r["group"] != "drawn"})
    out["by_preset"] = {f"{ge}/{go}": {m: mean_ci([r[m] for r in rows if (r["gamma_ego"],
                                                                         r["gamma_opponent"])
                                                   == (ge, go)]) for m in METRICS}
                        for ge, go in pairs}
    out["per_start"] = starts
    return out


TRUTH = {"yield": "fixed@0", "go": "fixed@1"}  # a driver who yields, one who takes the gap


def built(doc: dict, styles: list[dict], metrics=("ego_realised_reward", "welfare"),
          boot: int = 2000) -> dict:
    """The built family (``docs/results/tie_family.py --styles yield,go`` run with
    ``--opponent-driver log --held-gammas 0,1``): per style, the gap between holding the
    style's gamma (0 for a driver who yields, 1 for one who takes the gap) and holding
    0.5, and the share of it inference closes, with a bootstrap over starts."""
    style_of = {m["file"]: m["style"] for m in styles}
    files = [p["file"] for p in doc["settings"]["pairs"]]
    by = {(r["pair_index"], r["mode"]): r for r in doc["records"]}
    out = {}
    rng = np.random.default_rng(0)
    for style, truth in TRUTH.items():
        starts = [i for i in range(len(files)) if style_of.get(files[i]) == style
                  and all((i, m) in by for m in ("infer", "fixed", truth))]
        cells = {}
        for m in metrics:
            gap = np.array([by[(i, truth)][m] - by[(i, "fixed")][m] for i in starts], float)
            gain = np.array([by[(i, "infer")][m] - by[(i, "fixed")][m] for i in starts], float)
            g = mean_ci(gap)
            ratios = [gain[k].mean() / gap[k].mean() for k in
                      (rng.integers(0, len(starts), len(starts)) for _ in range(boot))
                      if gap[k].mean() != 0] if len(starts) > 1 else []
            cells[m] = {"gap": g, "gain": mean_ci(gain),
                        "share": float(gain.mean() / gap.mean()) if gap.mean() else None,
                        "share_ci95": [float(x) for x in np.percentile(ratios, [2.5, 97.5])]
                        if ratios else None,
                        "significant": bool(g["n"] > 1 and abs(g["mean"]) > g["ci95"])}
        cells["collisions"] = {m: int(sum(by[(i, m)]["collisions"] > 0 for i in starts))
                               for m in ("infer", "fixed", truth)}
        cells["at_fault"] = {m: int(sum(by[(i, m)]["at_fault"] > 0 for i in starts))
                             for m in ("infer", "fixed", truth)}
        cells["final_estimate"] = mean_ci([by[(i, "infer")]["final_estimate"] for i in starts])
        out[style] = {"starts": len(starts), "truth": truth, **cells}
    return out


def clearing(doc: dict, mode: str = "infer") -> dict:
    """Against recorded humans: per role, the median time to clear the conflict of the ego
    and of the human it replaced, a loop that never cleared counted as clearing after it
    (so that both medians are over the same loops), and the loops where the ego cleared
    no later than the human."""
    out = {}
    for role in ("leader", "follower"):
        rs = [r for r in doc["records"] if r["mode"] == mode and r.get("role") == role
              and "replaced" in r]
        if not rs:
            continue
        e = np.array([math.inf if r["ego_time_to_clear_s"] is None else
                      r["ego_time_to_clear_s"] for r in rs])
        h = np.array([math.inf if r["replaced"]["time_to_clear_s"] is None else
                      r["replaced"]["time_to_clear_s"] for r in rs])
        out[role] = {"loops": len(rs), "ego_median_s": float(np.median(e)),
                     "human_median_s": float(np.median(h)),
                     "ego_no_later": int((e <= h).sum()), "ego_never": int(np.isinf(e).sum()),
                     "human_never": int(np.isinf(h).sum())}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--out", help="where the figures go (default: each run's folder)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--styles", help="a built family's styles.json (tie_family.py): the "
                    "gap to holding each style's gamma instead of the oracle's")
    ap.add_argument("--clear", action="store_true", help="against recorded humans: the "
                    "time to clear of the ego and of the human it replaced, per role")
    a = ap.parse_args(argv)
    docs = {}
    if a.clear:
        for run in a.runs:
            doc = json.loads((Path(run) / "results.json").read_text())
            for role, c in clearing(doc).items():
                print(f"{doc['settings']['scenario']} {role}: median time to clear, ego "
                      f"{c['ego_median_s']:.2f} s, the human it replaced "
                      f"{c['human_median_s']:.2f} s "
                      f"(inf: not in the loop); the ego no later in {c['ego_no_later']} of "
                      f"{c['loops']} (never: ego {c['ego_never']}, human {c['human_never']})")
        return 0
    if a.styles:
        styles = json.loads(Path(a.styles).read_text())
        for run in a.runs:
            docs[run] = built(json.loads((Path(run) / "results.json").read_text()), styles)
        print(json.dumps(docs, indent=1) if a.json else _built_text(docs))
        return 0
    for run in a.runs:
        doc = json.loads((Path(run) / "results.json").read_text())
        s = summary(doc)
        docs[run] = s
        out = Path(a.out or run) / f"gap_map_{s['scenario']}.png"
        plot(gaps(doc["records"]), f"{s['scenario']}: {s['starts']} contested starts, "
             f"{s['loops']} paired loops", out)
        if not a.json:
            print(f"{s['scenario']}: {s['loops']} paired loops on {s['starts']} starts; who "
                  f"passed first changed in {s['order_changed_loops']}")
            for m in METRICS:
                w = s[f"starts_with_gap_{m}"]
                print(f"  starts with a significant oracle - fixed gap in {m}: {w['k']} of "
                      f"{w['n']} (Wilson 95% {w['wilson95'][0]:.2f}-{w['wilson95'][1]:.2f})")
            for st in s["per_start"]:
                if any(st["has_gap"].values()):
                    c = st["ego_realised_reward"]
                    print(f"    start {st['pair_index']}: free gap {st['free_gap_s']:+.2f} s, "
                          f"ego reward {c['mean']:+.3f} ± {c['ci95']:.3f}, welfare "
                          f"{st['welfare']['mean']:+.3f} ± {st['welfare']['ci95']:.3f}")
            print(f"  figure: {out}")
    if a.json:
        json.dump(docs, sys.stdout)
    return 0


def _built_text(docs: dict) -> str:
    lines = []
    for run, d in docs.items():
        for style, c in d.items():
            lines.append(f"{run}: {style} ({c['starts']} starts, truth held as {c['truth']}); "
                         f"infer's final estimate {c['final_estimate']['mean']:.2f}")
            for m in ("ego_realised_reward", "welfare"):
                x = c[m]
                share = "-" if x["share"] is None else (
                    f"{x['share']:.2f}" + (f" [{x['share_ci95'][0]:.2f}, "
                                          f"{x['share_ci95'][1]:.2f}]" if x["share_ci95"] else ""))
                lines.append(f"  {m}: truth - fixed {x['gap']['mean']:+.3f} ± "
                             f"{x['gap']['ci95']:.3f}{'' if x['significant'] else ' (n.s.)'}, "
                             f"infer - fixed {x['gain']['mean']:+.3f} ± {x['gain']['ci95']:.3f}, "
                             f"share {share}")
            lines.append(f"  loops with a contact (infer / fixed / truth): "
                         f"{' / '.join(str(v) for v in c['collisions'].values())}, at fault "
                         f"{' / '.join(str(v) for v in c['at_fault'].values())}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
