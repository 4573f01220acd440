"""The joint heads adapted to a new layout with a few recordings, pooled over the ways
to choose them (issue 47).

A layout's training files are split into folds of two consecutive files (or their
complements of four); for each fold both shipped ensembles (plain and taught the game)
are fine-tuned alike on its files and evaluated on every other file of the layout, with
``--per-case``:

    for F in 1,2 3,5 6,7; do  # DR_USA_Roundabout_EP's training files, two by two
      T=OUT/f${F//,/_}  # (no comma in the folder: the head lists are comma-separated)
      for S in 0 1 2; do N=$([ $S = 0 ] || echo _s$S)
        for H in joint joint_pairs; do
          phmcts train-joint --data-root $D --scenario DR_USA_Roundabout_EP --files $F \\
            --init checkpoints/${H}_ft_ma$N.pt --lr 1e-4 --seed $S --out $T/$H$N.pt
        done
      done
      phmcts evaluate-joint --protocol multi-agent --data-root $D \\
        --scenario DR_USA_Roundabout_EP --files <the other six> --cases 1000 --per-case \\
        --joint-checkpoint $T/joint.pt,$T/joint_s1.pt,$T/joint_s2.pt \\
        --game-checkpoint $T/joint_pairs.pt,... --json > OUT/fold_$F.json
    done
    python docs/results/adapt_folds.py OUT/fold_*.json --val 0,4 --out DIR

Each case's paired difference is averaged over the folds that held it out (a
validation file's over all of them, a training file's over the folds that did not
train on it), and the mean and 95% interval are over cases: so the pooled figure
counts every case once, whichever files taught the heads. Writes ``report.md`` (each
fold's figure and the pooled one, on all held-out cases and on the validation files')
and ``folds.png``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from phmcts.experiments.common import ci_text, mean_ci

PAIRS = (("game_taught", "learned"), ("learned", "cover_only"))
METRICS = ("minJointFDE", "consistent_minJointMR", "cross_collision_rate")


def case_differences(doc: dict, a: str, b: str | None, metric: str) -> dict:
    """``{(file, frame): a's score minus b's}`` of one run's ``per_case`` (``b`` None:
    a's score)."""
    return {(c["case"]["file"], c["case"]["frame"]): c["scores"][a][metric]
            - (0.0 if b is None else c["scores"][b][metric]) for c in doc["per_case"]}


def pooled(docs: list[dict], a: str, b: str | None, metric: str, files=None) -> dict:
    """``{mean, ci95, n}`` over cases of each case's difference averaged over the runs
    that hold it (only the cases of ``files``, if given)."""
    by_case: dict = {}
    for doc in docs:
        for key, d in case_differences(doc, a, b, metric).items():
            if files is None or key[0] in files:
                by_case.setdefault(key, []).append(d)
    return mean_ci([float(np.mean(v)) for v in by_case.values()])


def rows(docs: list[dict], names: list[str], files=None) -> list[list[str]]:
    """One row a fold and one pooled: learned's minJointFDE, then a cell a (pair,
    metric)."""
    def cells(group):
        level = ci_text(pooled(group, "learned", None, "minJointFDE", files), ".3f")
        return [level] + [ci_text(pooled(group, a, b, m, files), ".3f", signed=True)
                          for a, b in PAIRS for m in METRICS]
    return [[name] + cells([doc]) for doc, name in zip(docs, names)] + [
        ["pooled"] + cells(docs)]


def table(docs: list[dict], names: list[str], files=None) -> str:
    head = ["adapted on", "learned, minJointFDE"] + [f"{a} − {b}, {m}" for a, b in PAIRS
                                                     for m in METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows(docs, names, files)])


def plot(docs: list[dict], names: list[str], files, ax=None, adapted: str = "the joint heads"):
    """game_taught − learned in minJointFDE per fold and pooled, on all held-out cases
    and on the validation files' (m, 95% intervals)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if ax is None:
        ax = plt.subplots(figsize=(6, 3.2))[1]
    labels = names + ["pooled"]
    for k, (sel, what) in enumerate(((None, "all held-out files"), (files, "validation files"))):
        cells = [pooled([d], "game_taught", "learned", "minJointFDE", sel) for d in docs]
        cells.append(pooled(docs, "game_taught", "learned", "minJointFDE", sel))
        x = np.arange(len(labels)) + 0.18 * (2 * k - 1)
        ax.errorbar(x, [c["mean"] for c in cells], yerr=[c["ci95"] for c in cells],
                    fmt="o", capsize=3, label=what)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(np.arange(len(labels)), labels)
    ax.set_xlabel(f"the files {adapted} were adapted on")
    ax.set_ylabel("game_taught − learned,\nminJointFDE (m)")
    ax.legend(fontsize=8)
    return ax


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="evaluate-joint --per-case --json runs, a fold each")
    p.add_argument("--val", default="", help="the layout's validation files, e.g. 0,4")
    p.add_argument("--out", required=True)
    p.add_argument("--adapted", default="the joint heads",
                   help="what the folds adapted, for the title (e.g. 'the ensemble and the "
                   "joint heads')")
    args = p.parse_args(argv)
    docs = [json.loads(Path(f).read_text()) for f in args.runs]
    names = [Path(f).stem.removeprefix("fold_") for f in args.runs]
    val = {int(v) for v in args.val.split(",") if v}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    title = f"# {docs[0]['scenario']}: {args.adapted} adapted on some of its files, fold by fold"
    text = [title, "",
            "On every held-out case (each case averaged over the folds that held it out):",
            "", table(docs, names)]
    if val:
        text += ["", f"On the validation files ({args.val}) alone:", "",
                 table(docs, names, val)]
    (out / "report.md").write_text("\n".join(text) + "\n")
    ax = plot(docs, names, val or None, adapted=args.adapted)
    ax.figure.tight_layout()
    ax.figure.savefig(out / "folds.png", dpi=120)
    print(f"wrote {out / 'report.md'} and {out / 'folds.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
