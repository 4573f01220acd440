"""``phmcts train-law``: the learned law of the opponent, data and training from scratch.

Round 0 runs :mod:`phmcts.law.labels`'s loops on contested pairs of the scenario's
*training* files with the search law and labels their states with searches of the
opponent's own game; each relabelling round runs new loops with the previous round's
learned law, labels them and refits on all rows (:mod:`training.law`). The checkpoint
records the whole job's wall time, threads, states and searches.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from data.errors import DataError
from data.outputs import check_file, write_text

DEFAULT_SCENARIO = "DR_USA_Roundabout_FT"
PROGRESS = "progress.json"  # the wall time spent on a work folder, over resumed runs
PROBE_ITERATIONS = 6000  # a fifth of the planner's budget: the probe's share of the step


def add_source_args(p, many: bool = False) -> None:
    """``--data-root`` (default ``$INTERACTION_ROOT``) and ``--scenario`` (FT): the
    dataset's, or a layout of the synthetic family (no ``--data-root`` needed);
    ``many``: a comma list of them."""
    p.add_argument("--data-root", default=os.environ.get("INTERACTION_ROOT"), metavar="DIR",
                   help="default: $INTERACTION_ROOT")
    what = ("the scenarios whose training files the loops start from" if many else
            "the scenario whose files the loops start from")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   metavar="NAME[,NAME...]" if many else "NAME",
                   help=f"{what} (default {DEFAULT_SCENARIO}): the dataset's, or "
                        + ("layouts" if many else "a layout") + " of the synthetic family, "
                        "which need no --data-root (`phmcts synth --list`"
                        + ("; 'synthetic': every layout it trains on)" if many else ")"))


def add_train_law(sub, positive_int, non_negative_int) -> None:
    from ..wiring.loops import add_contest_args
    from ..wiring.vocabulary import budget
    p = sub.add_parser("train-law", help="learn the opponent's law of its first action "
                       "from the planner's own searches (resumable)")
    add_source_args(p, many=True)
    p.add_argument("--pairs", type=positive_int, default=40,
                   help="contested pairs of each scenario's training files per round "
                        "(each round its own: round r takes the r-th N of them)")
    p.add_argument("--rounds", type=non_negative_int, default=1,
                   help="relabelling rounds after the first (DAgger)")
    p.add_argument("--random-pairs", type=non_negative_int, default=1,
                   help="gamma pairs drawn from [0, 1]^2 per pair, beside one preset")
    p.add_argument("--extra", type=positive_int, default=2,
                   help="label searches per state at gammas drawn from [0, 1]")
    p.add_argument("--label-every", type=positive_int, default=2, metavar="K",
                   help="the extra searches on every K-th step of a loop")
    p.add_argument("--twin-every", type=positive_int, default=6, metavar="K",
                   help="every K-th step (a multiple of --label-every) a second seed "
                        "(the targets' noise floor)")
    p.add_argument("--iterations", type=budget, default=30000, help="per search")
    p.add_argument("--probe-iterations", type=non_negative_int, default=PROBE_ITERATIONS,
                   metavar="N", help="the probe search the law reads at every step, at "
                   "gamma 0.5 (0: the game's features alone)")
    p.add_argument("--duration", type=float, default=8.0, metavar="S")
    add_contest_args(p)
    p.add_argument("--members", type=positive_int, default=3)
    p.add_argument("--epochs", type=positive_int, default=60)
    p.add_argument("--threads", type=positive_int, default=2, help="torch threads to fit")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--checkpoint", metavar="PATH", help="the predictor (learned heuristic)")
    p.add_argument("--workers", type=positive_int, default=1)
    p.add_argument("--backend", choices=("processes", "ray"), default="processes")
    p.add_argument("--address", metavar="ADDR", help="with --backend ray: a cluster")
    p.add_argument("--work", metavar="DIR", help="the parts (default: OUT.parts)")
    p.add_argument("--resume", action="store_true", help="keep the parts a killed run wrote")
    p.add_argument("--quick", action="store_true",
                   help="1 pair, 1 s loops of 1,000 iterations, 3 epochs (a smoke test)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", required=True, metavar="PT")
    p.set_defaults(run=cmd_train_law)


def _settings(args) -> dict:
    from ..wiring.synth_sources import check_sources, parse_scenarios
    args.scenarios = parse_scenarios(args.scenario)
    check_sources(args.data_root, args.scenarios)
    if not 0 < args.duration <= 60:
        raise DataError("--duration must be in (0, 60] s")
    if args.address and args.backend != "ray":
        raise DataError("--address needs --backend ray")
    if args.address:
        from ..experiments.ray_backend import check_address
        check_address(args.address)
    if args.twin_every % args.label_every:
        raise DataError("--twin-every must be a multiple of --label-every")
    if args.quick:
        args.pairs, args.duration = 1, min(args.duration, 1.0)
        args.iterations, args.epochs, args.random_pairs = min(args.iterations, 1000), 3, 0
        args.probe_iterations = min(args.probe_iterations, 250)
    return {"scenario": ",".join(args.scenarios), "split": "train", "pairs": args.pairs,
            "rounds": args.rounds,
            "random_pairs": args.random_pairs, "extra": args.extra,
            "label_every": args.label_every, "twin_every": args.twin_every,
            "iterations": args.iterations, "probe_iterations": args.probe_iterations,
            "duration_s": args.duration, "max_gap_s": args.max_gap, "seed": args.seed}


def _run(jobs: list[dict], args, desc: str) -> list[dict]:
    from ..experiments.common import run_jobs
    from .labels import run_label_job
    if args.backend == "ray":
        from ..experiments.ray_backend import run_ray
        return run_ray(run_label_job, jobs, args.workers, desc, address=args.address)
    return run_jobs(run_label_job, jobs, args.workers, desc)


def _fit(rows: dict, args, torch_threads: int):
    import torch

    from models.law_net import LawNetConfig
    from planner.inference.law import N_FEATURES
    from planner.inference.probing import GAMMA_INPUTS, N_PROBE, gamma_inputs
    from training.law import LawTrainConfig, fit_law

    from .labels import counts_of
    torch.set_num_threads(torch_threads)
    x = rows["x"]
    probed = args.probe_iterations > 0
    if x.shape[1] != N_FEATURES + (N_PROBE if probed else 0):
        raise DataError(f"the parts hold {x.shape[1]} features per state, this run needs "
                        f"{N_FEATURES + (N_PROBE if probed else 0)}: start afresh "
                        "(without --resume) or match --probe-iterations")
    if probed:  # each row's per-action inputs at its own gamma
        x = np.concatenate([x, gamma_inputs(x, rows["gamma"])], 1)
    cfg = LawNetConfig(n_features=x.shape[1], per_action=len(GAMMA_INPUTS) if probed else 0,
                       probe_iterations=args.probe_iterations)
    tc = LawTrainConfig(members=args.members, epochs=args.epochs, seed=args.seed)
    g = np.stack([rows["gamma"], rows["gamma_ego"]], 1)
    fit = fit_law(x, g, counts_of(rows, cfg.n_actions), rows["group"], cfg, tc)
    return cfg, tc, fit


def _save(path: Path, cfg, tc, fit, meta: dict) -> None:
    from dataclasses import asdict

    from models.law_net import save_law
    save_law(path, cfg, fit.nets, fit.mean, fit.scale,
             meta | {"train_config": asdict(tc), "dev_nats": [round(d, 4) for d in fit.dev_nats],
                     "best_epochs": fit.epochs, "fit_wall_s": round(fit.wall_s, 1),
                     "temperature": round(fit.temperature, 4),
                     "ensemble_dev_nats": list(fit.ensemble_dev_nats)})


def _prepare_work(args) -> Path:
    work = Path(args.work or f"{args.out}.parts")
    if work.exists() and not args.resume:  # a fresh run starts from no parts
        for old in list(work.glob("r*/job*.npz")) + list(work.glob("law_r*.pt")) + [
                work / PROGRESS]:
            old.unlink(missing_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    return work


def _earlier_wall(work: Path) -> float:
    """The wall seconds earlier runs spent on this work folder (to each round's end)."""
    try:
        return float(json.loads((work / PROGRESS).read_text())["wall_s"])
    except (FileNotFoundError, KeyError, ValueError, TypeError, RecursionError):
        return 0.0  # (no progress, or an unreadable one: counted from this run on)


def _source_pairs(args, work: Path, per_round: int) -> list[list[dict]]:
    """Per round, its pairs: the r-th ``per_round`` contested pairs of each scenario's
    training files, each with the ``data_root`` it is read from (the synthetic layouts
    written into ``work``/synthetic)."""
    from ..wiring.loops import contested_pairs
    from ..wiring.synth_sources import roots_of
    rounds, per_source = args.rounds + 1, []
    for root, scenario in roots_of(args.data_root, args.scenarios, work / "synthetic"):
        ns = argparse.Namespace(**vars(args) | {"data_root": root, "scenario": scenario,
                                                "pairs": per_round * rounds})
        per_source.append([p | {"data_root": root} for p in contested_pairs(ns)])
    return [[p for ps in per_source for p in ps[r * per_round:(r + 1) * per_round]]
            for r in range(rounds)]


def cmd_train_law(args) -> int:
    from .labels import jobs_for, load_parts, part_ok
    t0 = time.perf_counter()
    settings = _settings(args)
    out = check_file(args.out, (".pt",), "law checkpoint")
    args.split, per_round = "train", args.pairs
    if args.checkpoint:  # the predictor loads, before any part is written
        from models.checkpoint import load_members
        load_members(args.checkpoint)
    work = Path(args.work or f"{args.out}.parts")
    fresh = not work.exists()
    try:  # (a bad scenario or too few pairs: no OUT.parts left behind)
        rounds = _source_pairs(args, work, per_round)
    except DataError:
        if fresh and work.exists():
            shutil.rmtree(work)
        raise
    pairs = [p for r in rounds for p in r]
    work = _prepare_work(args)
    earlier = _earlier_wall(work)
    base = {"data_root": args.data_root, "checkpoint": args.checkpoint,
            "iterations": args.iterations, "duration_s": args.duration,
            "probe_iterations": args.probe_iterations, "extra": args.extra,
            "label_every": args.label_every, "twin_every": args.twin_every, "work": str(work)}
    all_jobs, law = [], None
    for r in range(args.rounds + 1):
        jobs = jobs_for(rounds[r], r, args.random_pairs, args.seed, base | {"law": law})
        todo = [j for j in jobs if not part_ok(work, j)]
        if len(todo) < len(jobs):
            print(f"resume: round {r}: {len(jobs) - len(todo)} of {len(jobs)} loops done",
                  file=sys.stderr)
        _run(todo, args, f"round {r} loops")
        all_jobs += jobs
        rows = load_parts(work, all_jobs)
        cfg, tc, fit = _fit(rows, args, args.threads)
        law = str(work / f"law_r{r}.pt")
        _save(Path(law), cfg, tc, fit, {"round": r})
        write_text(work / PROGRESS, json.dumps(
            {"wall_s": earlier + time.perf_counter() - t0, "round": r}))
        print(f"round {r}: {len(rows['action']):,} rows, dev nats per member "
              + ", ".join(f"{d:.3f}" for d in fit.dev_nats), file=sys.stderr)
    meta = _meta(args, settings, rows, pairs, len(all_jobs))
    meta["train_wall_s"] = round(earlier + time.perf_counter() - t0, 1)
    meta["resumed"] = earlier > 0
    _save(out, cfg, tc, fit, meta)
    doc = {"out": str(out), **{k: meta[k] for k in ("train_wall_s", "states", "rows",
                                                       "searches", "loops", "noise_floor")},
           "dev_nats": [round(d, 4) for d in fit.dev_nats], "threads": meta["threads"]}
    _print_done(args, doc)
    return 0


def _meta(args, settings: dict, rows: dict, pairs: list[dict], loops: int) -> dict:
    """The checkpoint's record of how it was made (without its wall time)."""
    from planner.inference.law import FEATURES

    from .labels import noise_floor
    states = len({(int(g), int(k)) for g, k in zip(rows["group"], rows["step"])})
    # every row is one search (the loop's own opponent or a label search), every twin one
    # more: counted from the parts, so a resumed run counts the earlier runs' too
    searches = int(len(rows["action"]) + (rows["twin"] >= 0).sum())
    files = {}
    for p in pairs:
        files.setdefault(p["scenario"], set()).add(p["file"])
    return {"settings": settings, "files": {k: sorted(v) for k, v in files.items()},
            "states": states, "rows": int(len(rows["action"])), "searches": searches,
            # one probe of --probe-iterations per state (the loop's, which the law reads)
            "probe_searches": states if args.probe_iterations else 0,
            "loops": loops, "noise_floor": noise_floor(rows),
            "features": [f for f, _ in FEATURES],
            "threads": {"workers": args.workers, "torch_fit": args.threads,
                        "torch_loops": 1, "cores": os.cpu_count()},
            "command": getattr(args, "command_line", None)}


def _print_done(args, doc: dict) -> None:
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"law written to {doc['out']}: {doc['states']:,} states, {doc['rows']:,} rows, "
              f"{doc['searches']:,} searches in {doc['train_wall_s']:.0f} s; dev nats "
              + ", ".join(f"{d:.3f}" for d in doc["dev_nats"])
              + f"; two seeds agree {doc['noise_floor']['agreement']}")

