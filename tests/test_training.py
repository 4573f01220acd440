"""A tiny end-to-end train/evaluate run, checkpoints, resume and multi-process training."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from models.checkpoint import CheckpointError, load_members, read_checkpoint
from models.predictor import EnsemblePredictor
from phmcts.commands.cli import main

TINY = ["--hidden", "16", "--epochs", "1", "--max-windows", "300", "--batch-size", "64",
        "--threads", "1"]


def _train(root, out, cache, *extra):
    return main(["train", "--data-root", str(root), "--scenario", "SYN_Roundabout", "--out",
                 str(out), "--cache-dir", str(cache), *TINY, *extra])


@pytest.fixture(scope="module")
def tiny_checkpoint(synthetic_dataset, tmp_path_factory):
    d = tmp_path_factory.mktemp("ckpt")
    assert _train(synthetic_dataset, d / "m.pt", d / "cache", "--members", "2") == 0
    return d / "m.pt"


def test_train_writes_a_loadable_checkpoint_and_log(tiny_checkpoint):
    cfg, nets, meta = load_members(tiny_checkpoint)
    assert len(nets) == 2 and cfg.hidden == 16
    assert meta["train_files"] == {"SYN_Roundabout": [0, 1]}  # 002 is dev, 003 is val
    assert meta["dev_files"] == {"SYN_Roundabout": [2]}
    assert meta["cov_calibration"]["level"] == 0.9 and "train_wall_s" in meta
    assert "resume" not in read_checkpoint(tiny_checkpoint)
    log = tiny_checkpoint.with_suffix(".csv").read_text().splitlines()
    assert log[0].startswith("member,epoch,train_loss") and len(log) == 3


def test_evaluate_json(tiny_checkpoint, synthetic_dataset, tmp_path, capsys):
    code = main(["evaluate", "--checkpoint", str(tiny_checkpoint), "--data-root",
                 str(synthetic_dataset), "--scenario", "SYN_Roundabout", "--json",
                 "--cache-dir", str(tmp_path)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["windows"] > 10 and doc["files"] == [3]
    assert set(doc["model"]) == {"minADE6", "minFDE6", "MR6", "ADE1", "FDE1", "NLL",
                                 "coverage", "area90"}
    assert set(doc["model"]["coverage"]) == {"0.5", "0.9", "0.95"}
    assert set(doc["constant_velocity"]) == {"ADE", "FDE", "MR"}
    assert len(doc["member_nll"]) == 2
    assert doc["model"]["minFDE6"] <= doc["model"]["FDE1"] + 1e-9
    ck = doc["checkpoint"]  # how the checkpoint was made (issue 17, item 3)
    assert ck["members"] == 2 and ck["threads"] >= 1 and ck["train_wall_s"] > 0
    assert ck["files"] == {"SYN_Roundabout": [0, 1]} and ck["epochs"] >= 1
    assert doc["calibration"] == "banded"
    by = doc["coverage_by_disagreement"]  # the spread as a flag of under-coverage
    assert len(by["share"]) == len(by["coverage"]) == len(by["edges"]) + 1
    assert abs(sum(by["share"]) - 1) < 1e-3
    code = main(["evaluate", "--checkpoint", str(tiny_checkpoint), "--data-root",
                 str(synthetic_dataset), "--scenario", "SYN_Roundabout", "--json",
                 "--cache-dir", str(tmp_path), "--calibration", "none"])
    raw = json.loads(capsys.readouterr().out)
    assert code == 0 and raw["calibration"] == "none"
    assert raw["model"]["minADE6"] == doc["model"]["minADE6"]  # the means are not touched


def test_checkpoint_round_trip_gives_identical_predictions(tiny_checkpoint, synthetic_scene):
    from models.features import windows
    a = EnsemblePredictor.load(tiny_checkpoint, synthetic_scene.road_map)
    b = EnsemblePredictor.load(tiny_checkpoint, synthetic_scene.road_map)
    s = windows(synthetic_scene.tracks(), a.bank, a.cfg.features, 20)
    preds = a.predict(s, s["track_id"], s["frame"] * 0.1)
    again = b.predict(s, s["track_id"], s["frame"] * 0.1)
    assert len(preds) == len(s["origin"])
    for p, q in zip(preds, again):
        np.testing.assert_array_equal(p.modes, q.modes)
        assert p.modes.shape == (6, 30, 2) and p.dt == pytest.approx(0.1)


def test_corrupt_and_mismatched_checkpoints(tiny_checkpoint, tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_members(bad)
    doc = torch.load(tiny_checkpoint, weights_only=True)
    doc["config"]["hidden"] = 32
    torch.save(doc, tmp_path / "mismatch.pt")
    with pytest.raises(CheckpointError, match="does not match"):
        load_members(tmp_path / "mismatch.pt")
    doc["version"] = 99
    torch.save(doc, tmp_path / "v99.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        load_members(tmp_path / "v99.pt")
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a phmcts"):
        load_members(tmp_path / "other.pt")
    code = main(["evaluate", "--checkpoint", str(bad), "--data-root", str(tmp_path),
                 "--scenario", "X"])
    assert code == 2 and "Traceback" not in capsys.readouterr().err


def test_resume_continues_and_refuses_to_overwrite(synthetic_dataset, tmp_path):
    out = tmp_path / "r.pt"
    assert _train(synthetic_dataset, out, tmp_path / "c", "--members", "1") == 0
    assert _train(synthetic_dataset, out, tmp_path / "c", "--members", "1") == 2
    assert _train(synthetic_dataset, out, tmp_path / "c", "--members", "2", "--resume") == 0
    cfg, nets, meta = load_members(out)
    assert len(nets) == 2 and len(meta["member_metrics"]) == 2
    assert list((tmp_path / "c").glob("win_*.npz"))  # features were cached


def test_torchrun_two_processes(synthetic_dataset, tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--master_port", "29517", "-m", "phmcts.commands.cli", "train", "--data-root",
           str(synthetic_dataset), "--scenario", "SYN_Roundabout", "--out",
           str(tmp_path / "ddp.pt"), "--cache-dir", str(tmp_path / "c"), "--members", "1",
           *TINY]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    cfg, nets, meta = load_members(tmp_path / "ddp.pt")
    assert meta["world_size"] == 2 and len(nets) == 1


def test_jobs_train_members_in_workers_bit_for_bit(tiny_checkpoint, synthetic_dataset,
                                                   tmp_path):
    out = tmp_path / "j.pt"
    assert _train(synthetic_dataset, out, tiny_checkpoint.parent / "cache", "--members", "2",
                  "--jobs", "2") == 0
    a, b = read_checkpoint(tiny_checkpoint), read_checkpoint(out)
    assert b["meta"]["jobs"] == 2 and len(b["members"]) == 2
    for sa, sb in zip(a["members"], b["members"]):
        for k in sa:
            assert torch.equal(sa[k], sb[k]), k
    assert not list(tmp_path.glob(".*part*"))  # the members' part files are removed


def test_an_interrupted_member_resumes_from_its_part_file(synthetic_dataset, tmp_path,
                                                          monkeypatch):
    import training.members as members
    cache = tmp_path / "c"
    whole = tmp_path / "whole.pt"
    assert _train(synthetic_dataset, whole, cache, "--members", "1", "--epochs", "2") == 0
    calls = []
    real = members.write_log_row

    def stop_in_epoch_two(path, row, tb=None):
        calls.append(row["epoch"])
        if row["epoch"] == 2:
            raise KeyboardInterrupt
        real(path, row, tb)

    monkeypatch.setattr(members, "write_log_row", stop_in_epoch_two)
    out = tmp_path / "cut.pt"
    code = _train(synthetic_dataset, out, cache, "--members", "1", "--epochs", "2")
    assert code == 130 and calls == [1, 2]
    assert list(tmp_path.glob(".cut.member0.part.pt"))
    monkeypatch.setattr(members, "write_log_row", real)
    assert _train(synthetic_dataset, out, cache, "--members", "1", "--epochs", "2",
                  "--resume") == 0
    a, b = read_checkpoint(whole)["members"][0], read_checkpoint(out)["members"][0]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_part_files_resume_only_the_same_run(synthetic_dataset, tmp_path, monkeypatch,
                                             capsys):
    import training.members as members
    cache, out = tmp_path / "c", tmp_path / "p.pt"
    real = members.write_log_row

    def stop(path, row, tb=None):
        if row["epoch"] == 2:
            raise KeyboardInterrupt
        real(path, row, tb)

    monkeypatch.setattr(members, "write_log_row", stop)
    assert _train(synthetic_dataset, out, cache, "--members", "1", "--epochs", "2") == 130
    monkeypatch.setattr(members, "write_log_row", real)
    part = tmp_path / ".p.member0.part.pt"
    assert part.is_file()
    assert _train(synthetic_dataset, out, cache, "--members", "1", "--epochs", "2",
                  "--hidden", "24", "--resume") == 2  # another network: refused
    assert "another network config" in capsys.readouterr().err
    assert _train(synthetic_dataset, out, cache, "--members", "1", "--epochs", "1") == 0
    assert not part.exists()  # a fresh run removed the old run's part file


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal where no GPU is")
def test_device_cuda_without_a_gpu_is_a_one_line_error(synthetic_dataset, tmp_path, capsys):
    assert _train(synthetic_dataset, tmp_path / "g.pt", tmp_path / "c", "--device",
                  "cuda") == 2
    err = capsys.readouterr().err
    assert "no CUDA device" in err and "Traceback" not in err
    assert not (tmp_path / "g.pt").exists()
    assert _train(synthetic_dataset, tmp_path / "g.pt", tmp_path / "c", "--device",
                  "tpu") == 2


@pytest.mark.parametrize("flag,value", [("--reflect", "1.5"), ("--fde-weight", "-1"),
                                        ("--reflect", "nan")])
def test_bad_training_switches_are_one_line_errors(synthetic_dataset, tmp_path, capsys,
                                                   flag, value):
    assert _train(synthetic_dataset, tmp_path / "b.pt", tmp_path / "c", flag, value) == 2
    err = capsys.readouterr().err
    assert "TrainConfig" in err and "Traceback" not in err and len(err.splitlines()) == 1
    assert not (tmp_path / "b.pt").exists()


def test_worker_log_rows_reach_tensorboard_from_the_parent(tmp_path):
    from training.members import replay_log_rows, write_log_row

    class Board:
        def __init__(self):
            self.got = []

        def add_scalar(self, tag, value, step):
            self.got.append((tag, value, step))

    log = tmp_path / "log.csv"
    for m in (0, 1):
        for epoch in (1, 2):
            write_log_row(log, {"member": m, "epoch": epoch, "train_loss": 1.0 / epoch,
                                "minADE": 0.5, "minFDE": 1.0, "MR": 0.1, "NLL": -1.0,
                                "cov90": 0.9})
    tb = Board()
    replay_log_rows(log, 1, tb)
    assert {t for t, _, _ in tb.got} == {f"member1/{k}" for k in
                                          ("train_loss", "minADE", "minFDE", "MR", "NLL",
                                           "cov90")}
    assert sorted({s for _, _, s in tb.got}) == [1001, 1002]
    assert ("member1/train_loss", 0.5, 1002) in tb.got


def test_evaluate_plots_the_coverage_by_horizon(tiny_checkpoint, synthetic_dataset, tmp_path,
                                                capsys):
    args = ["evaluate", "--checkpoint", str(tiny_checkpoint), "--data-root",
            str(synthetic_dataset), "--scenario", "SYN_Roundabout", "--json",
            "--cache-dir", str(tmp_path / "c")]
    assert main(args + ["--plot", str(tmp_path / "cov.png")]) == 0
    doc = json.loads(capsys.readouterr().out)
    by_step = doc["coverage_by_step"]
    assert set(by_step) == {"0.5", "0.9", "0.95"} and len(by_step["0.9"]) == 30
    assert np.mean(by_step["0.9"]) == pytest.approx(doc["model"]["coverage"]["0.9"],
                                                     abs=1e-3)
    assert (tmp_path / "cov.png").stat().st_size > 1000
    assert main(args + ["--plot", str(tmp_path / "cov.txt")]) == 2  # checked first
    assert not (tmp_path / "cov.txt").exists()


def test_coverage_by_disagreement_bins_windows_by_the_spread_share():
    from training.evaluate import coverage_by_disagreement
    b, f = 40, 3
    eye = np.eye(2)[None, None, None]
    a = np.broadcast_to(eye, (b, 1, f, 2, 2)).copy()
    e = np.zeros_like(a)
    e[20:] = 0.5 * a[20:]  # windows 0-19: no spread (bin 0); 20-39: 0.5 x A (bin 3)
    modes = np.zeros((b, 1, f, 2))
    fut = np.zeros((b, f, 2))
    fut[:20, :, 0] = 0.1  # inside any 90% ellipse
    fut[20:30, :, 0] = 10.0  # far outside
    doc = coverage_by_disagreement(modes, a + e, a, e, {"fut": fut})
    assert doc["edges"] == [0.1, 0.2, 0.4, 0.8]
    assert doc["share"] == [0.5, 0.0, 0.0, 0.5, 0.0]
    assert doc["coverage"][0] == 1.0 and doc["coverage"][3] == 0.5
    assert doc["coverage"][1] is None


def test_resume_refuses_another_config_or_a_member_that_does_not_fit(
        tiny_checkpoint, synthetic_dataset, tmp_path, capsys):
    """``train --resume`` continues only the run it was asked for (issue 30): other
    network or training switches, more members than asked, or a member of another shape
    are one line, before any windows are built."""
    import shutil
    out = tmp_path / "m.pt"
    shutil.copy(tiny_checkpoint, out)
    rest = [a for i, a in enumerate(TINY) if "--hidden" not in TINY[max(0, i - 1):i + 1]]
    for extra, says in ((["--members", "2", "--hidden", "32"], "another network: hidden 16"),
                        (["--members", "1", "--hidden", "16"], "holds 2 members, --members asks 1"),
                        (["--members", "2", "--hidden", "16", "--lr", "0.01"],
                         "lr 0.002 (asked 0.01)")):
        assert main(["train", "--data-root", str(synthetic_dataset), "--scenario",
                     "SYN_Roundabout", "--out", str(out), "--cache-dir", str(tmp_path / "c"),
                     *rest, "--resume", *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
    doc = read_checkpoint(out)
    doc.pop("net_config")
    doc["members"][0] = {k: v[..., :1] if v.ndim else v for k, v in doc["members"][0].items()}
    torch.save(doc, out)
    assert _train(synthetic_dataset, out, tmp_path / "c", "--members", "2", "--resume") == 2
    assert "does not" in capsys.readouterr().err


def test_train_into_a_folder_not_yet_made(synthetic_dataset, tmp_path):
    """(issue 45) `--out "new dir/ü/t.pt"`: the folders are made (the log once failed
    there, after the windows were built)."""
    out = tmp_path / "new dir" / "ü" / "t.pt"
    assert _train(synthetic_dataset, out, tmp_path / "cache", "--members", "1") == 0
    assert out.is_file() and out.with_suffix(".csv").is_file()


def test_train_on_validation_files_only_is_bad_input(synthetic_root, tmp_path, capsys):
    """(issue 45) a scenario whose every file is listed for validation: exit 1 after the
    set-up; now one line, exit 2, before any window is built."""
    import shutil
    root = tmp_path / "r"
    shutil.copytree(synthetic_root, root)
    (root / "recorded_trackfiles" / "validation-set-list_INTERACTION-dataset_v1.txt"
     ).write_text("SYN_Roundabout\nvehicle_tracks_000\n")
    assert _train(root, tmp_path / "t.pt", tmp_path / "cache") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no training files" in err[0]
    assert not (tmp_path / "t.pt").exists()


def test_a_damaged_feature_cache_entry_is_rebuilt(synthetic_dataset, tmp_path):
    """(issue 45) a truncated cache entry, or one holding other arrays, failed `evaluate`;
    both are rebuilt now, to the same windows."""
    from models.features import FeatureConfig
    from training.windows import build_windows
    cfg, cache = FeatureConfig(), tmp_path / "cache"
    first = build_windows(synthetic_dataset, {"SYN_Roundabout": [0]}, cfg, 5, cache, False)
    entry = next(cache.glob("win_*.npz"))
    for damage in (lambda p: p.write_bytes(p.read_bytes()[:200]),
                   lambda p: np.savez(p, origin=np.zeros((3, 2), np.float32))):
        damage(entry)
        again = build_windows(synthetic_dataset, {"SYN_Roundabout": [0]}, cfg, 5, cache,
                              False)
        assert len(again) == len(first)
        np.testing.assert_array_equal(again.samples["hist"], first.samples["hist"])


def test_an_unwritable_feature_cache_is_skipped(synthetic_dataset, tmp_path):
    """(issue 45) a read-only home: the cache could not be skipped without --cache-dir;
    a cache that cannot be written now only costs the features again."""
    from models.features import FeatureConfig
    from training.windows import build_windows
    blocker = tmp_path / "file"
    blocker.write_text("x")
    ws = build_windows(synthetic_dataset, {"SYN_Roundabout": [0]}, FeatureConfig(), 5,
                       blocker / "cache", False)
    assert len(ws) > 0


def test_fine_tune_an_ensemble_on_chosen_files(tiny_checkpoint, synthetic_dataset, tmp_path,
                                              capsys):
    """``train --init E --files F``: member m starts from E's member m (at a vanishing
    learning rate it stays there), the network is E's own, no dev share is cut from the
    few files and E's covariance calibration is kept; bad combinations are one line."""
    out = tmp_path / "ft.pt"
    rest = ["--init", str(tiny_checkpoint), "--files", "2", "--members", "2"]
    assert _train(synthetic_dataset, out, tmp_path / "c", *rest, "--lr", "1e-12",
                  "--hidden", "32") == 0
    init, doc = read_checkpoint(tiny_checkpoint), read_checkpoint(out)
    assert doc["config"] == init["config"]  # --hidden 32 is not asked of a fine-tune
    assert doc["meta"]["train_files"] == {"SYN_Roundabout": [2]}
    assert doc["meta"]["dev_files"] == {}
    assert doc["meta"]["cov_calibration"] == init["meta"]["cov_calibration"]
    assert doc["meta"]["train_config"]["init"] == str(tiny_checkpoint)
    for a, b in zip(init["members"], doc["members"]):
        assert all(torch.allclose(a[k].float(), b[k].float(), atol=1e-6) for k in a)
    moved = tmp_path / "moved.pt"
    assert _train(synthetic_dataset, moved, tmp_path / "c", *rest) == 0
    assert not all(torch.equal(a[k], b[k]) for a, b in
                   zip(init["members"], read_checkpoint(moved)["members"]) for k in a)
    capsys.readouterr()
    for extra, says in ((["--init", str(tiny_checkpoint), "--members", "3"],
                         "holds 2 members, --members asks 3"),
                        (["--init", str(tmp_path / "none.pt")], "no such checkpoint"),
                        (["--files", "2", "--max-files", "1"], "exactly one --scenario"),
                        (["--files", "9"], "9")):
        bad = tmp_path / "bad.pt"
        assert _train(synthetic_dataset, bad, tmp_path / "c", *extra) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0] and not bad.exists(), err
