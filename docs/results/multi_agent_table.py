"""The multi-agent track's table and figure from ``evaluate-joint --protocol multi-agent
--json`` runs, one a scenario (issue 47).

    for S in DR_USA_Roundabout_FT DR_USA_Roundabout_EP DR_USA_Intersection_MA \\
             DR_USA_Intersection_EP0; do
      phmcts evaluate-joint --protocol multi-agent --data-root $D --scenario $S \\
        --cases 1000 --json > OUT/$S.json
    done
    for S in DR_USA_Roundabout_EP DR_USA_Intersection_EP0; do  # (never trained on)
      phmcts evaluate-joint --protocol multi-agent --data-root $D --scenario $S \
        --split all --cases 1000 --json > OUT/${S}_all.json
    done
    python docs/results/multi_agent_table.py OUT/*.json --out docs/results/joint_three

(the default heads; ``docs/results/joint_multi_agent`` is the same with the two-layout
heads named, ``--joint-checkpoint checkpoints/joint_ft_ma.pt,...`` and
``--game-checkpoint checkpoints/joint_pairs_ft_ma.pt,...``.)

Writes ``report.md`` (per scenario, each method's metrics, mean ± 95% over cases, the
paired differences and the time a case), ``min_joint_fde.png`` and
``games_minus_learned.png`` (each game's paired difference from ``learned``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from phmcts.experiments.common import ci_text

METRICS = ("minJointADE", "minJointFDE", "cross_collision_rate", "minJointMR",
           "consistent_minJointMR")
SHORT = {"DR_USA_Roundabout_FT": "FT", "DR_USA_Roundabout_EP": "EP",
         "DR_USA_Intersection_MA": "MA", "DR_USA_Intersection_EP0": "EP0"}


def label(doc: dict) -> str:
    """The scenario's short name, with its files or its split where it is not the
    validation files."""
    name = SHORT.get(doc["scenario"], doc["scenario"])
    if doc.get("files"):
        return f"{name} files {','.join(map(str, doc['files']))}"
    return name if doc.get("split", "val") == "val" else f"{name} {doc['split']}"


def scenario_lines(doc: dict) -> list[str]:
    name = label(doc)
    out = [f"### {name} ({doc['cases']} cases, {doc['agents_per_case']:.1f} agents a case)",
           "", "| method | " + " | ".join(METRICS) + " | ms a case |",
           "| --- |" + " --- |" * (len(METRICS) + 1)]
    for m, by in doc["methods"].items():
        out.append(f"| {m} | " + " | ".join(ci_text(by[k], ".3f") for k in METRICS)
                   + f" | {1000 * doc['time_per_case_s'][m]:.0f} |")
    out += ["", "| paired difference | " + " | ".join(METRICS) + " |",
            "| --- |" + " --- |" * len(METRICS)]
    for d, by in doc["differences"].items():
        out.append(f"| {d} | " + " | ".join(ci_text(by[k], ".3f", signed=True)
                                            for k in METRICS) + " |")
    if "where" in doc:
        out += where_lines(doc["where"])
    return out + [""]


def where_lines(where: dict) -> list[str]:
    """The table of where each game adds and costs (paired, minJointFDE / consistent
    minJointMR) per group of cases."""
    games = [d for d in next(iter(where.values())) if d != "cases"]
    out = ["", "Where the game adds and costs (paired, minJointFDE / consistent minJointMR):",
           "", "| cases | n | " + " | ".join(d.replace("_minus_", " − ") for d in games)
           + " |", "| --- | --- |" + " --- |" * len(games)]
    for g, by in where.items():
        out.append(f"| {g} | {by['cases']} | " + " | ".join(
            " / ".join(ci_text(by[d][k], ".3f", signed=True)
                       for k in ("minJointFDE", "consistent_minJointMR"))
            for d in games) + " |")
    return out


def plot(docs: list[dict], ax=None):
    """minJointFDE per method, one group of bars a scenario (95% intervals)."""
    import matplotlib.pyplot as plt
    if ax is None:
        _, ax = plt.subplots(figsize=(7.5, 4.2), layout="constrained")
    methods = list(docs[0]["methods"])
    w = 0.8 / len(methods)
    for j, m in enumerate(methods):
        mean = [d["methods"][m]["minJointFDE"]["mean"] for d in docs]
        ci = [d["methods"][m]["minJointFDE"]["ci95"] for d in docs]
        ax.bar(np.arange(len(docs)) + (j - (len(methods) - 1) / 2) * w, mean, w, yerr=ci,
               capsize=2, label=m)
    ax.set_xticks(range(len(docs)), [label(d) for d in docs])
    ax.set_ylabel("minJointFDE (m)")
    ax.legend(fontsize=7, ncols=4, loc="upper center", bbox_to_anchor=(0.5, -0.1))
    return ax.figure


def plot_differences(docs: list[dict], metric: str = "minJointFDE", ax=None):
    """Each game's paired difference from the learned predictor per scenario, with its
    95% interval: below 0 the game predicts better."""
    import matplotlib.pyplot as plt
    if ax is None:
        _, ax = plt.subplots(figsize=(7.5, 3.6), layout="constrained")
    diffs = [d for d in docs[0]["differences"] if d.endswith("_minus_learned")]
    w = 0.8 / len(diffs)
    for j, d in enumerate(diffs):
        by = [doc["differences"][d][metric] for doc in docs]
        ax.errorbar(np.arange(len(docs)) + (j - (len(diffs) - 1) / 2) * w,
                    [b["mean"] for b in by], yerr=[b["ci95"] for b in by], fmt="o",
                    capsize=3, label=d.replace("_minus_", " − "))
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(range(len(docs)), [label(d) for d in docs])
    ax.set_ylabel(f"{metric} difference (m)" if "FDE" in metric else f"{metric} difference")
    ax.legend(fontsize=7, ncols=2)
    return ax.figure


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    docs = [json.loads(Path(r).read_text()) for r in args.runs]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from data.plotting import save
    save(plot(docs), out / "min_joint_fde.png")
    save(plot_differences(docs), out / "games_minus_learned.png")
    lines = ["# Joint prediction on the multi-agent track's protocol", "",
             "Commands: the module docstring of `docs/results/multi_agent_table.py`. "
             "Mean ± 95% over cases; differences paired over the same cases.", ""]
    if "heads" in docs[0]:
        lines += ["Joint heads: " + "; ".join(
            f"{k} {v if isinstance(v, str) else ', '.join(v)}"  # (the ensemble: one path)
            for k, v in docs[0]["heads"].items()), ""]
    for d in docs:
        lines += scenario_lines(d)
    lines += ["![minJointFDE](min_joint_fde.png)", "",
              "![each game minus learned](games_minus_learned.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
