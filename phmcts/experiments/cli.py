"""``phmcts experiment search|merge``.

Each run writes into ``--out DIR``: ``results.json`` (settings, one record per job and
the summary; deterministic, so a sharded and merged run equals a whole one),
``run.json`` (the command, the shard and the wall times, which no two runs share),
``report.md`` and PNG figures.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from data.errors import DataError

from . import search as S
from .common import (load_results, mean_ci, parse_shard, run_jobs, select_pairs, shard,
                     write_json)

TIMING_KEYS = ("wall_time_s",)


def add_experiment(sub, positive_int, non_negative_int) -> None:
    p = sub.add_parser("experiment", help="experiments over many real scenes")
    ex = p.add_subparsers(dest="experiment", required=True, parser_class=type(p))
    s = ex.add_parser("search", help="reward vs iterations, depth and visits per layer")
    s.add_argument("--data-root", default=os.environ.get("INTERACTION_ROOT"), metavar="DIR")
    s.add_argument("--scenario", required=True, metavar="NAME")
    s.add_argument("--split", choices=("val", "train", "all"), default="val")
    s.add_argument("--pairs", type=positive_int, default=20)
    s.add_argument("--seeds", type=positive_int, default=5)
    s.add_argument("--methods", default=",".join(S.DEFAULT_METHODS),
                   help="comma list of method[/heuristic[/sv|xy]]")
    s.add_argument("--iterations", default=",".join(map(str, S.DEFAULT_ITERATIONS)))
    s.add_argument("--gamma-ego", type=float, default=0.5)
    s.add_argument("--gamma-opponent", type=float, default=0.5)
    s.add_argument("--checkpoint", metavar="PATH", help="predictor of the learned heuristic")
    s.add_argument("--workers", type=positive_int, default=1)
    s.add_argument("--shard", metavar="i/n")
    s.add_argument("--quick", action="store_true", help="4 pairs, 2 seeds, 3 budgets")
    s.add_argument("--out", required=True, metavar="DIR")
    s.set_defaults(run=cmd_search)
    m = ex.add_parser("merge", help="merge the results of shards into one run")
    m.add_argument("inputs", nargs="+", metavar="DIR")
    m.add_argument("--out", required=True, metavar="DIR")
    m.set_defaults(run=cmd_merge)


def _methods(text: str) -> list[str]:
    out = []
    for spec in (t.strip() for t in text.split(",") if t.strip()):
        method, heuristic, space = S.parse_method(spec)
        if method not in ("ph-mcts", "mcts", "ibr") or heuristic not in (
                "noisy-gt", "learned", "none") or space not in ("sv", "xy"):
            raise DataError(f"bad method {spec!r}: expected method[/heuristic[/sv|xy]]")
        out.append(spec)
    if not out:
        raise DataError("--methods is empty")
    return out


def _iterations(text: str) -> list[int]:
    try:
        vals = sorted({int(t) for t in text.split(",") if t.strip()})
    except ValueError:
        raise DataError(f"bad --iterations {text!r}: expected numbers like 100,1000") from None
    if not vals or vals[0] < 1:
        raise DataError("--iterations needs positive numbers")
    return vals


def _write(out: Path, doc: dict, timings: list, command: str, shard_spec) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "results.json", doc)
    wall = mean_ci([t["wall_time_s"] * 1000 for t in timings]) if timings else None
    write_json(out / "run.json", {"command": command, "shard": list(shard_spec),
                                  "timings": timings, "wall_ms_per_plan": wall})


def _split_timing(records: list[dict]) -> tuple[list[dict], list[dict]]:
    det, timing = [], []
    for r in records:
        det.append({k: v for k, v in r.items() if k not in TIMING_KEYS})
        timing.append({k: r[k] for k in ("pair_index", "seed", "method", "iterations")}
                      | {k: r[k] for k in TIMING_KEYS})
    return det, timing


def _with_wall(summary: dict, timings: list, top: int) -> dict:
    """Adds each method's mean wall time per plan at the largest budget."""
    for m, t in summary["at_max_iterations"].items():
        t["wall_ms"] = mean_ci([1000 * x["wall_time_s"] for x in timings
                                  if x["method"] == m and x["iterations"] == top])
    return summary


def cmd_search(args) -> int:
    if not args.data_root:
        raise DataError("--data-root is required (or set INTERACTION_ROOT)")
    methods, its = _methods(args.methods), _iterations(args.iterations)
    for g in (args.gamma_ego, args.gamma_opponent):
        if not 0 <= g <= 1:
            raise DataError(f"gamma must be in [0, 1], got {g}")
    n_pairs, seeds = args.pairs, args.seeds
    if args.quick:
        n_pairs, seeds, its = min(n_pairs, 4), min(seeds, 2), list(S.QUICK_ITERATIONS)
    spec = parse_shard(args.shard)
    out = Path(args.out)
    pairs = select_pairs(args.data_root, args.scenario, args.split, n_pairs)
    settings = {"scenario": args.scenario, "split": args.split, "n_pairs": n_pairs,
                "seeds": seeds, "methods": methods, "iterations": its,
                "gamma_ego": args.gamma_ego, "gamma_opponent": args.gamma_opponent,
                "pairs": [{k: p[k] for k in ("file", "ego_id", "opponent_id", "frame")}
                          for p in pairs]}
    jobs = shard(S.make_jobs(pairs, seeds, methods, its, args.data_root, args.checkpoint,
                             (args.gamma_ego, args.gamma_opponent)), spec)
    records = run_jobs(S.run_job, jobs, args.workers, "search")
    det, timings = _split_timing(records)
    command = args.command_line
    doc = {"experiment": "search", "settings": settings, "records": det,
           "summary": S.aggregate(det, methods, its)}
    _write(out, doc, timings, command, spec)
    S.report(_for_report(doc, timings, command), out)
    return 0


def _for_report(doc: dict, timings: list, command: str) -> dict:
    s = json.loads(json.dumps(doc["summary"]))
    _with_wall(s, timings, max(doc["settings"]["iterations"]))
    return doc | {"summary": s, "command": command}


def cmd_merge(args) -> int:
    inputs = [Path(p) for p in args.inputs]
    docs = load_results(inputs)
    runs = [json.loads((p / "run.json").read_text()) if (p / "run.json").is_file() else {}
            for p in inputs]
    settings = docs[0]["settings"]
    keyed = {}
    for d in docs:
        for r in d["records"]:
            keyed[(r["pair_index"], r["seed"], r["method"], r["iterations"])] = r
    order = {m: i for i, m in enumerate(settings["methods"])}
    records = [keyed[k] for k in sorted(keyed, key=lambda k: (k[0], k[1], order[k[2]], k[3]))]
    timings = [t for r in runs for t in r.get("timings", [])]
    doc = {"experiment": docs[0]["experiment"], "settings": settings, "records": records,
           "summary": S.aggregate(records, settings["methods"], settings["iterations"])}
    command = " && ".join([r.get("command", "?") for r in runs] + [args.command_line])
    out = Path(args.out)
    _write(out, doc, timings, command, (1, 1))
    S.report(_for_report(doc, timings, command), out)
    return 0
