"""``phmcts experiment search|closed-loop|joint|heuristics|identifiability|opponent-model|
groups|inference-value|merge``.

Every experiment is a module with the same five parts: ``add_args`` (its own options),
``build(args) -> (settings, jobs)`` (the whole, deterministic job list; seeds are part
of the jobs), ``run_job(job) -> record``, ``aggregate(records, settings) -> summary`` and
``report(doc, timings, out) -> markdown``; ``TIMING_KEYS`` names the record fields that
are wall times. This module runs them alike. Each run writes into ``--out DIR``:

* ``results.json`` — settings, one record per job (tagged with its ``job_index`` in the
  whole list) and the summary. It holds no wall time, so the same seeds and shards give
  the same file whether run whole or sharded and merged;
* ``run.json`` — the command, the shard, the wall times and the machine's environment
  (:mod:`phmcts.wiring.provenance`), which no two runs share;
* ``report.md`` and PNG figures;

``--traffic`` (every experiment; ``job["traffic"]``, default ``predicted``) is what the
planners check of the other recorded vehicles (:mod:`data.traffic`).
* while it runs, ``journal.jsonl``: each finished job's record, fsync'd as it finishes
  (:mod:`.store`), so a killed run loses only the jobs in flight and ``--resume``
  finishes it with the same ``results.json`` as an uninterrupted run.

``merge`` refuses shards whose records of the same job disagree and keeps identical
copies once.
"""

from __future__ import annotations

import os
import sys
from functools import partial
from pathlib import Path

from data.errors import DataError
from data.dataset import SPLITS
from data.outputs import check_folder

from . import (closed_loop, env_baselines, groups, heuristics, identifiability,
    inference_value, joint, opponent_model, search)
from ..wiring.vocabulary import add_calibration_arg, add_traffic_arg, at_most
from .common import parse_shard, run_jobs, shard
from .store import Journal, load_results, load_run, merged_records, resumed, write_json

EXPERIMENTS = {"search": search, "closed-loop": closed_loop, "joint": joint,
               "heuristics": heuristics, "identifiability": identifiability,
               "opponent-model": opponent_model, "groups": groups,
               "inference-value": inference_value, "env-baselines": env_baselines}


def add_experiment(sub, positive_int, non_negative_int) -> None:
    p = sub.add_parser("experiment", help="experiments over many real scenes")
    ex = p.add_subparsers(dest="experiment", required=True, parser_class=type(p))
    for name, mod in EXPERIMENTS.items():
        s = ex.add_parser(name, help=mod.HELP)
        s.add_argument("--data-root", default=os.environ.get("INTERACTION_ROOT"),
                       metavar="DIR", help="default: $INTERACTION_ROOT")
        s.add_argument("--scenario", required=True, metavar="NAME")
        split = getattr(mod, "DEFAULT_SPLIT", "val")
        s.add_argument("--split", choices=SPLITS, default=split,
                       help=f"which files the pairs come from (default: {split})")
        s.add_argument("--pairs", type=at_most(100_000, "pairs to run"),
                       default=mod.DEFAULT_PAIRS)
        s.add_argument("--seeds", type=at_most(1_000, "seeds per pair"), default=5)
        mod.add_args(s, positive_int)
        s.add_argument("--checkpoint", metavar="PATH",
                       help="predictor of the learned heuristic and of predicted traffic")
        add_traffic_arg(s)
        add_calibration_arg(s)
        s.add_argument("--workers", type=positive_int, default=1,
                       help="processes (with --backend ray and no --address: Ray's CPUs)")
        s.add_argument("--backend", choices=("processes", "ray"), default="processes",
                       help="run the jobs in local processes or as Ray tasks")
        s.add_argument("--address", metavar="ADDR",
                       help="with --backend ray: a running cluster (default: a local one)")
        s.add_argument("--shard", metavar="i/n", help="run the i-th of n shares of the jobs")
        s.add_argument("--quick", action="store_true", help=mod.QUICK_HELP)
        s.add_argument("--out", required=True, metavar="DIR")
        s.add_argument("--resume", action="store_true",
                       help="keep the jobs a killed run in --out finished; run the rest")
        s.set_defaults(run=cmd_run)
    m = ex.add_parser("merge", help="merge the results of shards into one run")
    m.add_argument("inputs", nargs="+", metavar="DIR")
    m.add_argument("--out", required=True, metavar="DIR")
    m.set_defaults(run=cmd_merge)


def _run_one(name: str, job: dict) -> dict:
    return EXPERIMENTS[name].run_job(job) | {"job_index": job["job_index"]}


def _split_timing(records: list[dict], keys) -> tuple[list[dict], list[dict]]:
    det = [{k: v for k, v in r.items() if k not in keys} for r in records]
    timing = [{"job_index": r["job_index"]} | {k: r[k] for k in keys} for r in records
              if all(k in r for k in keys)]  # records resumed from results.json have none
    return det, timing


def _publish(mod, out: Path, doc: dict, timings: list, command: str, spec,
             shards: list | None = None) -> None:
    """Write results.json, run.json (``environment``: this machine's record, and for a
    merge ``shard_environments``: each shard's) and the report."""
    from ..wiring.provenance import environment
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "results.json", doc)
    run = {"command": command, "shard": list(spec), "timings": timings,
           "environment": environment()}
    if shards is not None:
        run["shard_environments"] = [r.get("environment") for r in shards]
    write_json(out / "run.json", run)
    mod.report(doc | {"command": command}, timings, out)
    print(f"wrote {out / 'results.json'}, {out / 'run.json'} and {out / 'report.md'}",
          file=sys.stderr)


def cmd_run(args) -> int:
    if not args.data_root:
        raise DataError("--data-root is required (or set INTERACTION_ROOT)")
    mod = EXPERIMENTS[args.experiment]
    if args.address and args.backend != "ray":
        raise DataError("--address needs --backend ray")
    if args.address:
        from .ray_backend import check_address
        check_address(args.address)
    spec = parse_shard(args.shard)
    out = check_folder(args.out)
    _check_checkpoints(args)  # (before any work, and before --out is made)
    settings, jobs = mod.build(args)
    settings = settings | {"n_jobs": len(jobs), "traffic": args.traffic,
                           "calibration": args.calibration}
    for k, job in enumerate(jobs):
        job["job_index"], job["traffic"] = k, args.traffic
        job["calibration"] = args.calibration
    mine = shard(jobs, spec)
    if not mine:
        raise DataError(f"--shard {spec[0]}/{spec[1]} holds no job: this run has "
                        f"{len(jobs)} job{'s' * (len(jobs) != 1)}")
    done, in_journal = resumed(out, mine, settings) if args.resume else ({}, True)
    if done:
        _check_aggregates(mod, list(done.values()), settings, out)
        print(f"resume: {len(done)} of {len(mine)} jobs already done", file=sys.stderr)
    journal = Journal(out, resume=args.resume)
    if not in_journal:  # from results.json: into the journal, which then holds them all
        for k in sorted(done):
            journal.append(jobs[k], done[k])
    todo = [j for j in mine if j["job_index"] not in done]
    run = run_jobs
    if args.backend == "ray":
        from .ray_backend import run_ray
        run = partial(run_ray, address=args.address)
    fresh = run(partial(_run_one, args.experiment), todo, args.workers, args.experiment,
                on_done=journal.append)
    records = sorted([*done.values(), *fresh], key=lambda r: r["job_index"])
    det, timings = _split_timing(records, mod.TIMING_KEYS)
    doc = {"experiment": args.experiment, "settings": settings, "records": det,
           "summary": mod.aggregate(det, settings)}
    _publish(mod, out, doc, timings, args.command_line, spec)
    journal.close(remove=True)
    return 0


def _check_checkpoints(args) -> None:
    """The predictor's and the learned law's checkpoints load (else one line, exit 2)."""
    if args.checkpoint:
        from models.checkpoint import load_members
        load_members(args.checkpoint)
    if getattr(args, "law_checkpoint", None):
        from models.law_net import load_law
        load_law(args.law_checkpoint)


def _check_aggregates(mod, records: list[dict], settings: dict, out: Path) -> None:
    """The resumed records make a summary (a record the journal holds but the report
    could not read is found now, not after every remaining job has run)."""
    det, _ = _split_timing(sorted(records, key=lambda r: r["job_index"]), mod.TIMING_KEYS)
    try:
        mod.aggregate(det, settings)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
        raise DataError(f"{out}: the resumed records are not complete records of this "
                        f"experiment ({type(e).__name__}: {e}); run without --resume to "
                        "start over") from None


def cmd_merge(args) -> int:
    inputs = [Path(p) for p in args.inputs]
    out = check_folder(args.out)
    docs = load_results(inputs)
    name = docs[0]["experiment"]
    if name not in EXPERIMENTS:
        raise DataError(f"unknown experiment {name!r} in {inputs[0]}")
    mod = EXPERIMENTS[name]
    runs = [load_run(p) for p in inputs]
    settings = docs[0]["settings"]
    records = merged_records(docs, inputs)
    if len(records) != settings.get("n_jobs", len(records)):
        print(f"merge: {len(records)} of {settings['n_jobs']} jobs present", file=sys.stderr)
    timings = sorted({t["job_index"]: t for r in runs for t in r.get("timings", [])}.values(),
                     key=lambda t: t["job_index"])
    try:
        summary = mod.aggregate(records, settings)
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise DataError(f"the records in {', '.join(map(str, inputs))} are not complete "
                        f"{name} records ({type(e).__name__}: {e})") from None
    doc = {"experiment": name, "settings": settings, "records": records,
           "summary": summary}
    command = " && ".join([str(r.get("command", "?")) for r in runs] + [args.command_line])
    _publish(mod, out, doc, timings, command, (1, 1), shards=runs)
    return 0
