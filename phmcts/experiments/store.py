"""What an experiment writes and reads: the durable journal of finished jobs, atomic JSON
files, and validated ``results.json`` / ``run.json`` for ``merge``.

**The journal** (``OUT/journal.jsonl``): one JSON line per finished job, written and
``fsync``'d as the job finishes, ``{"job": fingerprint, "record": {...}}``; the
fingerprint is the SHA-1 of the job's canonical JSON (every field that decides its
result, its index included). A killed run loses at most the jobs still running;
``--resume`` takes the journal's records whose fingerprint matches a job of the new run
(a record of a job that is not in the new run is refused: other settings) and runs the
rest. A half-written last line (the kill came mid-write) is dropped. Records are plain
JSON, so a record read back is the record written, and the resumed ``results.json`` is
byte-identical to an uninterrupted run's. The journal is removed once ``results.json``
is written; ``--resume`` on a finished run takes its ``results.json`` records.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from data.errors import DataError
from data.outputs import write_text

JOURNAL = "journal.jsonl"


def fingerprint(job: dict) -> str:
    return hashlib.sha1(json.dumps(job, sort_keys=True).encode()).hexdigest()


def write_json(path: Path, doc: dict) -> None:
    write_text(path, json.dumps(doc, indent=1, sort_keys=True))


class Journal:
    """Appends finished jobs' records to ``out/journal.jsonl``, durably."""

    def __init__(self, out: Path, resume: bool) -> None:
        self.path = out / JOURNAL
        out.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a" if resume else "w", encoding="utf-8")

    def append(self, job: dict, record: dict) -> None:
        self._f.write(json.dumps({"job": fingerprint(job), "record": record},
                                 sort_keys=True) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self, remove: bool = False) -> None:
        self._f.close()
        if remove:
            self.path.unlink(missing_ok=True)


def resumed(out: Path, jobs: list[dict], settings: dict) -> tuple[dict[int, dict], bool]:
    """``({job_index: record}, in_journal)``: the jobs already done in ``out`` (its
    journal, else a finished ``results.json`` of the same ``settings``: ``in_journal``
    False); refuses records of other jobs."""
    want = {fingerprint(j): j["job_index"] for j in jobs}
    done = {}
    path = out / JOURNAL
    if path.is_file():
        lines = path.read_bytes().split(b"\n")
        for k, raw in enumerate(lines):
            if not raw.strip():
                continue
            try:
                entry = json.loads(raw)
                key, record = entry["job"], entry["record"]
            except (ValueError, KeyError, TypeError, RecursionError):  # (200,000 brackets)
                if k >= len(lines) - 2:  # the last line, cut by the kill
                    continue
                raise DataError(f"{path}, line {k + 1}: not a journal entry") from None
            if key not in want:
                raise DataError(f"{path}, line {k + 1}: a job of another run (other "
                                "settings); run without --resume to start over")
            if not isinstance(record, dict) or record.get("job_index") != want[key]:
                raise DataError(f"{path}, line {k + 1}: its record is not job "
                                f"{want[key]}'s; run without --resume to start over")
            done[want[key]] = record
        check_records(list(done.values()), settings, str(path))
        return done, True
    if (out / "results.json").is_file():
        doc = load_results([out])[0]
        if doc["settings"] != json.loads(json.dumps(settings)):
            raise DataError(f"{out / 'results.json'} is a run of other settings; run "
                            "without --resume to start over")
        for r in doc["records"]:
            if r["job_index"] in want.values():
                done[r["job_index"]] = r
    return done, False


AXES = (("pair_index", "pairs"), ("group_index", "groups"), ("seed", "seeds"),
        ("preset", "presets"), ("method", "methods"), ("heuristic", "heuristics"),
        ("agents", "agents"))  # record field -> the settings field that spans it


def check_records(records: list, settings: dict, where: str) -> None:
    """Every record inside its run's job grid: ``job_index`` below ``n_jobs``, and each
    field of :data:`AXES` among the settings' values (an ``_index`` below their count,
    ``seed`` below ``seeds``); else :class:`DataError` naming ``where``."""
    n_jobs = settings.get("n_jobs")
    for k, r in enumerate(records):
        if not isinstance(r, dict) or not _whole(r.get("job_index")):
            raise DataError(f"{where}: record {k} has no job_index (a whole number >= 0)")
        if isinstance(n_jobs, int) and r["job_index"] >= n_jobs:
            raise DataError(f"{where}: record {k} is job {r['job_index']} of a run of "
                            f"{n_jobs} jobs")
        for key, axis in AXES:
            if key in r and axis in settings and not _on_axis(r[key], settings[axis], key):
                raise DataError(f"{where}: record {k} has {key} {r[key]!r}, not one of the "
                                f"run's {axis}")


def _whole(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _on_axis(value, allowed, key: str) -> bool:
    if isinstance(allowed, int) and not isinstance(allowed, bool):
        return _whole(value) and value < allowed
    if key.endswith("_index"):
        return _whole(value) and value < len(allowed)
    return isinstance(allowed, list) and value in allowed


def _load_json(f: Path):
    try:
        return json.loads(f.read_bytes())
    except (ValueError, UnicodeDecodeError, RecursionError) as e:  # (nested past the stack)
        raise DataError(f"{f} is not valid JSON ({type(e).__name__})") from None
    except OSError as e:
        raise DataError(f"cannot read {f} ({e.strerror})") from None


def _check_doc(doc, f: Path) -> dict:
    if not isinstance(doc, dict):
        raise DataError(f"{f}: expected an object with experiment, settings and records, "
                        f"got {type(doc).__name__}")
    for key, kind in (("experiment", str), ("settings", dict), ("records", list)):
        if not isinstance(doc.get(key), kind):
            raise DataError(f"{f}: field '{key}' missing or not a {kind.__name__}")
    check_records(doc["records"], doc["settings"], str(f))
    return doc


def load_results(paths: list[Path]) -> list[dict]:
    """The ``results.json`` of each path (a run folder or the file), validated, all of
    the same experiment and settings."""
    docs = []
    for p in paths:
        f = p / "results.json" if p.is_dir() else p
        if not f.is_file():
            raise DataError(f"no results.json in {p}")
        docs.append(_check_doc(_load_json(f), f))
    kinds = {d["experiment"] for d in docs}
    if len(kinds) != 1:
        raise DataError(f"cannot merge different experiments: {sorted(kinds)}")
    settings = {json.dumps(d["settings"], sort_keys=True) for d in docs}
    if len(settings) != 1:
        raise DataError("cannot merge runs with different settings")
    return docs


def load_run(p: Path) -> dict:
    """A run folder's ``run.json`` (``{}`` if it has none), validated."""
    f = p / "run.json"
    if not p.is_dir() or not f.is_file():
        return {}
    run = _load_json(f)
    if not isinstance(run, dict) or not isinstance(run.get("timings", []), list) or any(
            not isinstance(t, dict) or not isinstance(t.get("job_index"), int)
            for t in run.get("timings", [])):
        raise DataError(f"{f}: expected an object with a list of timings by job_index")
    return run


def merged_records(docs: list[dict], paths: list[Path]) -> list[dict]:
    """The records of all shards in job order; identical copies of a job's record are
    kept once, differing ones refused."""
    keyed, origin = {}, {}
    for d, p in zip(docs, paths):
        for r in d["records"]:
            k = r["job_index"]
            if k in keyed and keyed[k] != r:
                raise DataError(f"{origin[k]} and {p} disagree on job {k}: not shards of "
                                "one run")
            keyed[k], origin[k] = r, p
    return [keyed[k] for k in sorted(keyed)]
