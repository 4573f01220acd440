"""Shared machinery of ``phmcts experiment``: sharding, workers, intervals (the pairs they
run come from :mod:`phmcts.wiring.pairs`).

A run is a sorted list of *jobs* (plain dicts). ``--shard i/n`` keeps the jobs whose
position ``k`` in that list has ``k % n == i - 1``; every job is deterministic given its
fields (seeds are part of the job), so shards merged with ``phmcts experiment merge``
give the same ``results.json`` as one whole run.
"""

from __future__ import annotations

import math
import os
import re
from argparse import ArgumentTypeError
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np
from tqdm import tqdm

from data.errors import DataError

from ..wiring.vocabulary import budget


def parse_shard(text: str | None) -> tuple[int, int]:
    if text is None:
        return 1, 1
    m = re.fullmatch(r"(\d+)/(\d+)", text.strip())
    if not m or not 1 <= int(m.group(1)) <= int(m.group(2)):
        raise DataError(f"bad --shard {text!r}: expected i/n with 1 <= i <= n")
    return int(m.group(1)), int(m.group(2))


def shard(jobs: list[dict], spec: tuple[int, int]) -> list[dict]:
    i, n = spec
    return [j for k, j in enumerate(jobs) if k % n == i - 1]


def check_gamma(g: float) -> float:
    if not 0 <= g <= 1:
        raise DataError(f"gamma must be in [0, 1], got {g}")
    return g


def parse_iterations(text: str) -> list[int]:
    try:
        vals = sorted({int(t) for t in text.split(",") if t.strip()})
    except ValueError:
        raise DataError(f"bad --iterations {text!r}: expected numbers like 100,1000") from None
    if not vals or vals[0] < 1:
        raise DataError("--iterations needs positive numbers")
    try:
        budget(str(vals[-1]))
    except ArgumentTypeError as e:
        raise DataError(f"--iterations: {e}") from None
    return vals


def pair_settings(args, n_pairs: int, pairs: list[dict]) -> dict:
    """The settings every experiment records about where its pairs come from."""
    return {"scenario": args.scenario, "split": args.split, "n_pairs": n_pairs,
            "seeds": args.seeds, "pairs": [{k: p[k] for k in ("file", "ego_id",
                                                                "opponent_id", "frame")}
                                           for p in pairs]}


def collect(finished, jobs: list[dict], desc: str, on_done=None) -> list[dict]:
    """The results of ``finished`` (``(position, result)`` pairs in the order the jobs
    finish) in job order, with a progress bar; ``on_done(job, result)`` is called as each
    arrives (the runs' journal)."""
    out = [None] * len(jobs)
    with tqdm(total=len(jobs), desc=desc, unit="job", disable=None) as bar:
        for k, result in finished:
            out[k] = result
            if on_done is not None:
                on_done(jobs[k], result)
            bar.update()
    return out


def run_jobs(fn, jobs: list[dict], workers: int, desc: str, on_done=None) -> list[dict]:
    """``fn(job) -> dict`` over the jobs in ``workers`` local processes (see
    :func:`collect`), never more processes than jobs or cores (a pool starts every
    worker up front: ``--workers 100000`` once made 2,000 processes)."""
    workers = min(workers, len(jobs), os.cpu_count() or 1)
    if workers <= 1:
        return collect(((k, fn(j)) for k, j in enumerate(jobs)), jobs, desc, on_done)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    with ProcessPoolExecutor(workers) as ex:
        futures = {ex.submit(fn, j): k for k, j in enumerate(jobs)}
        return collect(((futures[f], f.result()) for f in as_completed(futures)), jobs,
                       desc, on_done)


def ci_text(c: dict, fmt: str = ".2f", signed: bool = False) -> str:
    """A :func:`mean_ci` cell (or a paired difference's ``{mean, ci95}``) as ``mean ±
    half-width``, the mean with its sign if ``signed`` (``–`` without values)."""
    if c["mean"] is None:
        return "–"
    return f"{c['mean']:{'+' if signed else ''}{fmt}} ± {c['ci95']:{fmt}}"


def mean_ci(values) -> dict:
    """Mean and 95% normal interval half-width of ``values``."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return {"mean": None, "ci95": None, "n": 0}
    half = 1.96 * v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else 0.0
    return {"mean": float(v.mean()), "ci95": float(half), "n": int(len(v))}
