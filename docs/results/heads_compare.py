"""Two joint-head ensembles over the same cases, paired case by case (issue 47).

Each argument is a pair of ``evaluate-joint --protocol multi-agent --per-case --json``
runs over the same cases, ``A,B`` (A's heads, then B's; the same scenario and files),
for instance the heads trained on three layouts against the shipped ones:

    for S in FT MA EP EP0; do  # and EP's all files with --split all
      phmcts evaluate-joint --protocol multi-agent --data-root $D --scenario S \\
        --cases 1000 --per-case --json > OUT/shipped_S.json
      phmcts evaluate-joint ... --joint-checkpoint A1,A2,A3 --game-checkpoint G1,G2,G3 \\
        > OUT/three_S.json
    done
    python docs/results/heads_compare.py OUT/three_FT.json,OUT/shipped_FT.json ... \\
      --names "three layouts,shipped" --out DIR

For every pair of runs and every method of :data:`METHODS`, A's score minus B's on
each case they share, the mean and 95% interval over those cases; and each run's own
``game_taught − learned`` beside it, so the table says both whether A's learned
predictor is the better one and whether the game adds on top of it. Writes
``paired.md`` (beside ``multi_agent_table.py``'s ``report.md`` of A's runs, if the same
folder).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from phmcts.experiments.common import ci_text, mean_ci

METHODS = ("learned", "game_taught")
METRICS = ("minJointFDE", "consistent_minJointMR", "cross_collision_rate")


def scores(doc: dict, method: str, metric: str) -> dict:
    """``{(file, frame): score}`` of one run's ``per_case``."""
    return {(c["case"]["file"], c["case"]["frame"]): c["scores"][method][metric]
            for c in doc["per_case"]}


def paired(a: dict, b: dict) -> dict:
    """``{mean, ci95, n}`` of ``a[k] - b[k]`` over the keys both hold."""
    return mean_ci([a[k] - b[k] for k in a.keys() & b.keys()])


def label(doc: dict) -> str:
    """A run's scenario, which of its files (the split or the listed files) and how many
    heads its learned predictor pools."""
    where = doc.get("split") or ",".join(map(str, doc.get("files") or []))
    heads = len(doc.get("heads", {}).get("learned") or [])
    return f"{doc['scenario']} ({where}, {doc['cases']} cases, {heads} head{'s' * (heads != 1)})"


def row(doc_a: dict, doc_b: dict, metric: str) -> list[str]:
    """A − B for each method, then ``game_taught − learned`` within A and within B."""
    across = [paired(scores(doc_a, m, metric), scores(doc_b, m, metric)) for m in METHODS]
    within = [paired(scores(d, "game_taught", metric), scores(d, "learned", metric))
              for d in (doc_a, doc_b)]
    return [ci_text(c, ".3f", signed=True) for c in across + within]


def report(pairs: list[tuple[dict, dict]], names: tuple[str, str]) -> str:
    """One table a metric, a row a pair of runs (labelled by A's run)."""
    a, b = names
    head = ["cases"] + [f"{m}: {a} − {b}" for m in METHODS] + [
        f"game_taught − learned, {n}" for n in names]
    text = [f"# Joint heads paired by case: {a} against {b}", ""]
    for metric in METRICS:
        text += [f"## {metric}", "", "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
        text += ["| " + " | ".join([label(da)] + row(da, db, metric)) + " |"
                 for da, db in pairs]
        text.append("")
    return "\n".join(text)


def _load(arg: str) -> tuple[dict, dict]:
    parts = arg.split(",")
    if len(parts) != 2:
        raise SystemExit(f"{arg!r}: expected two runs, A,B")
    docs = tuple(json.loads(Path(p).read_text()) for p in parts)
    if docs[0]["scenario"] != docs[1]["scenario"]:
        raise SystemExit(f"{arg!r}: the runs are of different scenarios")
    if any("per_case" not in d for d in docs):
        raise SystemExit(f"{arg!r}: both runs need --per-case")
    return docs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pairs", nargs="+", help="A,B: two --per-case runs over the same cases")
    p.add_argument("--names", default="A,B", help="the two head ensembles' names, A,B")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    names = tuple(args.names.split(","))
    if len(names) != 2:
        raise SystemExit("--names: expected two names, A,B")
    text = report([_load(a) for a in args.pairs], names)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "paired.md").write_text(text)
    print(f"wrote {out / 'paired.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
