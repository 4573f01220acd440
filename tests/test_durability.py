"""A killed experiment loses nothing: the journal, --resume, and merge's refusals."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from phmcts.commands.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _args(root, out, *extra):
    return ["experiment", "search", "--data-root", str(root), "--scenario",
            "SYN_Roundabout", "--pairs", "1", "--seeds", "2", "--methods",
            "ph-mcts/noisy-gt,mcts", "--iterations", "100,300,1000,3000", "--out",
            str(out), *extra]


def _kill_after(args, journal: Path, lines: int, timeout_s: float = 120.0) -> None:
    """Starts the CLI, SIGKILLs it once the journal holds ``lines`` lines."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, "-m", "phmcts.commands.cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    try:
        while time.time() - t0 < timeout_s and proc.poll() is None:
            if journal.is_file() and journal.read_text().count("\n") >= lines:
                break
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()


def test_a_killed_run_resumes_to_the_same_results(synthetic_dataset, tmp_path, capsys):
    whole = tmp_path / "whole"
    assert main(_args(synthetic_dataset, whole)) == 0
    assert not (whole / "journal.jsonl").exists()  # removed once results.json is written
    killed = tmp_path / "killed"
    _kill_after(_args(synthetic_dataset, killed), killed / "journal.jsonl", 3)
    kept = (killed / "journal.jsonl").read_text().count("\n")
    assert 3 <= kept < 16 and not (killed / "results.json").exists()
    with open(killed / "journal.jsonl", "a") as f:
        f.write('{"job": "half a li')  # a kill in the middle of a write
    capsys.readouterr()
    assert main(_args(synthetic_dataset, killed, "--resume", "--workers", "2")) == 0
    assert f"resume: {kept} of 16 jobs already done" in capsys.readouterr().err
    assert (killed / "results.json").read_bytes() == (whole / "results.json").read_bytes()
    run = json.loads((killed / "run.json").read_text())
    assert sorted(t["job_index"] for t in run["timings"]) == list(range(16))
    assert run["environment"]["packages"]["numpy"]  # the machine's record (issue 45)
    # resuming a finished run reruns nothing and changes nothing
    assert main(_args(synthetic_dataset, killed, "--resume")) == 0
    assert (killed / "results.json").read_bytes() == (whole / "results.json").read_bytes()
    capsys.readouterr()  # a finished run of other settings is not taken for this one
    assert main(_args(synthetic_dataset, killed, "--resume", "--gamma-ego", "0.7")) == 2
    assert "a run of other settings" in capsys.readouterr().err


def test_resume_refuses_another_runs_journal(synthetic_dataset, tmp_path, capsys):
    out = tmp_path / "r"
    _kill_after(_args(synthetic_dataset, out), out / "journal.jsonl", 1)
    code = main(_args(synthetic_dataset, out, "--resume", "--gamma-ego", "0.7"))
    err = capsys.readouterr().err
    assert code == 2 and "a job of another run" in err and len(err.strip().splitlines()) == 1


def _results(tmp_path, name, doc):
    d = tmp_path / name
    d.mkdir()
    (d / "results.json").write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return d


@pytest.mark.parametrize("doc, says", [
    ([], "expected an object"), ("null", "expected an object"),
    ({"experiment": "search", "settings": {}}, "field 'records'"),
    ({"experiment": "search", "settings": {}, "records": [{"x": 1}]}, "record 0 has no job_index"),
    ("\x89PNG\x00\xff garbage", "not valid JSON"),
])
def test_merge_refuses_malformed_results(tmp_path, capsys, doc, says):
    d = _results(tmp_path, "a", doc)
    code = main(["experiment", "merge", str(d), "--out", str(tmp_path / "m")])
    err = capsys.readouterr().err
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m").exists()


def test_merge_refuses_disagreeing_shards_and_dedupes_identical(synthetic_dataset, tmp_path,
                                                                 capsys):
    s1, s2 = tmp_path / "s1", tmp_path / "s2"
    assert main(_args(synthetic_dataset, s1, "--shard", "1/2")) == 0
    assert main(_args(synthetic_dataset, s2, "--shard", "2/2")) == 0
    assert main(["experiment", "merge", str(s1), str(s2), str(s1), "--out",
                 str(tmp_path / "m")]) == 0  # s1 twice: identical copies kept once
    merged = json.loads((tmp_path / "m" / "results.json").read_text())
    assert [r["job_index"] for r in merged["records"]] == list(range(16))
    doc = json.loads((s2 / "results.json").read_text())
    doc["records"][0]["job_index"] = 0  # job 0 of s1, with other numbers
    bad = _results(tmp_path, "bad", doc)
    capsys.readouterr()
    code = main(["experiment", "merge", str(s1), str(bad), "--out", str(tmp_path / "m2")])
    err = capsys.readouterr().err
    assert code == 2 and "disagree on job 0" in err
    (s2 / "run.json").write_text("{not json")
    code = main(["experiment", "merge", str(s1), str(s2), "--out", str(tmp_path / "m3")])
    assert code == 2 and "run.json is not valid JSON" in capsys.readouterr().err


@pytest.mark.parametrize("change, says", [
    (lambda r: r.__setitem__("job_index", 99), "is job 99 of a run of 16 jobs"),
    (lambda r: r.__setitem__("pair_index", 50), "pair_index 50, not one of the run's pairs"),
    (lambda r: r.__setitem__("method", "ph-mcts/oracle"), "method 'ph-mcts/oracle'"),
    (lambda r: r.__setitem__("seed", 7), "seed 7, not one of the run's seeds"),
])
def test_merge_refuses_a_record_outside_its_runs_grid(synthetic_dataset, tmp_path, capsys,
                                                       change, says):
    """A record naming a job, a pair, a method or a seed its run never had is refused,
    not left out of the report (issue 30)."""
    s1 = tmp_path / "s1"
    assert main(_args(synthetic_dataset, s1, "--shard", "1/2")) == 0
    doc = json.loads((s1 / "results.json").read_text())
    change(doc["records"][-1])
    bad = _results(tmp_path, "bad", doc)
    capsys.readouterr()
    assert main(["experiment", "merge", str(bad), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
    assert not (tmp_path / "m").exists()


def test_resume_refuses_a_corrupt_record_before_running_anything(synthetic_dataset, tmp_path,
                                                                  capsys):
    """A journal line with a valid fingerprint and a record the report cannot read: one
    line at the start, no job run, the journal left as it was."""
    out = tmp_path / "r"
    _kill_after(_args(synthetic_dataset, out), out / "journal.jsonl", 2)
    lines = (out / "journal.jsonl").read_text().splitlines()
    entry = json.loads(lines[0])
    del entry["record"]["interaction_gain"]
    lines[0] = json.dumps(entry)
    (out / "journal.jsonl").write_text("\n".join(lines) + "\n")
    before = (out / "journal.jsonl").read_text()
    capsys.readouterr()
    assert main(_args(synthetic_dataset, out, "--resume")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not complete records" in err[0], err
    assert (out / "journal.jsonl").read_text() == before
    entry["record"]["job_index"] = 5
    (out / "journal.jsonl").write_text(json.dumps(entry) + "\n")
    assert main(_args(synthetic_dataset, out, "--resume")) == 2
    assert "is not job" in capsys.readouterr().err


def test_a_bad_checkpoint_is_found_before_the_output_folder(synthetic_dataset, tmp_path,
                                                             capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    out = tmp_path / "never"
    assert main(_args(synthetic_dataset, out, "--checkpoint", str(bad))) == 2
    assert "corrupt" in capsys.readouterr().err and not out.exists()


def test_json_nested_past_the_stack_is_bad_input(synthetic_dataset, tmp_path, capsys):
    """(issue 45) 200,000 nested brackets in a journal line (`--resume`) or a results.json
    given to `merge` ended in a RecursionError, exit 1."""
    deep = b"[" * 200_000 + b"]" * 200_000
    run = tmp_path / "deep"
    run.mkdir()
    (run / "results.json").write_bytes(deep)
    code = main(["experiment", "merge", str(run), "--out", str(tmp_path / "m")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "is not valid JSON (RecursionError)" in err[0]
    out = tmp_path / "r"
    out.mkdir()
    (out / "journal.jsonl").write_bytes(deep + b"\n" + b'{"job": 1, "record": {}}\n' * 2)
    code = main(_args(synthetic_dataset, out, "--resume"))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "line 1: not a journal entry" in err[0]
