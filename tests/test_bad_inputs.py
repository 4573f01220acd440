"""Bad input by family (issue 16): every case exits 2 with one stderr line naming the
file (and line or field), no traceback, and nothing written."""

import pickle
import re
import shutil

import numpy as np
import pytest

from phmcts.commands.cli import main

SCEN = "SYN_Roundabout"


@pytest.fixture
def root(synthetic_root, tmp_path):
    """A private copy of the one-file synthetic dataset, to break."""
    dst = tmp_path / "data"
    shutil.copytree(synthetic_root, dst)
    return dst


def _csv(root):
    return root / "recorded_trackfiles" / SCEN / "vehicle_tracks_000.csv"


def _osm(root):
    return root / "maps" / f"{SCEN}.osm"


def _bad(args, capsys, *says):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for s in says:
        assert s in lines[0], lines[0]
    return lines[0]


def _scenes(root):
    return ["scenes", "--data-root", root, "--scenario", SCEN, "--json"]


def _set_cell(root, line: int, column: str, value: str, whole_track: bool = False):
    rows = _csv(root).read_text().splitlines()
    col = rows[0].split(",").index(column)
    track = rows[line - 1].split(",")[0]
    for k in range(1, len(rows)):
        cells = rows[k].split(",")
        if k == line - 1 or (whole_track and cells[0] == track):
            cells[col] = value
            rows[k] = ",".join(cells)
    _csv(root).write_text("\n".join(rows) + "\n")


def test_track_values_no_vehicle_has(root, capsys):
    _set_cell(root, 5, "x", "1e308")
    _bad(_scenes(root), capsys, "vehicle_tracks_000.csv, line 5, column 'x'",
         "not a value a vehicle has")


def test_a_whole_track_out_of_range(root, capsys):
    _set_cell(root, 3, "y", "1e308", whole_track=True)
    _bad(_scenes(root), capsys, "line 2, column 'y'")


def test_a_huge_track_id(root, capsys):
    _set_cell(root, 4, "track_id", "1e23")
    _bad(_scenes(root), capsys, "line 4, column 'track_id'", "not a value a vehicle has")


def test_a_speed_no_car_reaches(root, capsys):
    _set_cell(root, 7, "vx", "250")
    _bad(_scenes(root), capsys, "line 7, column 'vx'")


def test_a_byte_that_is_not_utf8(root, capsys):
    data = bytearray(_csv(root).read_bytes())
    at = [m.start() for m in re.finditer(b"car", data)][5]  # in data line 7
    data[at:at + 3] = b"c\xffr"
    _csv(root).write_bytes(bytes(data))
    _bad(_scenes(root), capsys, "vehicle_tracks_000.csv, line 7", "not UTF-8")


def test_a_byte_order_mark_is_accepted(root, capsys):
    _csv(root).write_bytes(b"\xef\xbb\xbf" + _csv(root).read_bytes())
    assert main([str(a) for a in _scenes(root)]) == 0
    assert '"pairs"' in capsys.readouterr().out


def test_a_map_without_its_nodes(root, capsys, tmp_path):
    text = _osm(root).read_text()
    _osm(root).write_text("\n".join(x for x in text.splitlines() if "<node" not in x))
    png = tmp_path / "show.png"
    _bad(["show", "--data-root", root, "--scenario", SCEN, "--out", png], capsys,
         f"{SCEN}.osm")
    _bad(["plan", "--data-root", root, "--scenario", SCEN, "--iterations", "100"], capsys,
         f"{SCEN}.osm")
    assert not png.exists()


def test_a_map_far_from_the_tracks(root, capsys):
    text = _osm(root).read_text()
    shifted = re.sub(r'lat="([-\d.]+)"', lambda m: f'lat="{float(m.group(1)) + 10:.9f}"', text)
    _osm(root).write_text(shifted)
    _bad(_scenes(root), capsys, "does not cover", "vehicle_tracks_000.csv")


def test_folders_where_files_belong(root, capsys, tmp_path):
    kept = shutil.copy(_osm(root), tmp_path / "kept.osm")
    _osm(root).unlink()
    _osm(root).mkdir()
    _bad(_scenes(root), capsys, f"{SCEN}.osm should be the map file")
    _osm(root).rmdir()
    shutil.copy(kept, _osm(root))
    val = root / "recorded_trackfiles" / "validation-set-list_INTERACTION-dataset_v1.txt"
    val.unlink(missing_ok=True)
    val.mkdir()
    _bad(["experiment", "search", "--data-root", root, "--scenario", SCEN, "--quick",
          "--out", root / "o"], capsys, "should be the validation list file")
    assert not (root / "o").exists()


def _checkpoint(tmp_path, doc):
    import torch
    path = tmp_path / "bad.pt"
    torch.save(doc, path)
    return path


@pytest.mark.parametrize("change, says", [
    (lambda d: d.pop("members"), "field 'members'"),
    (lambda d: d.__setitem__("members", [[1, 2]]), "members[0] is not a state dict"),
    (lambda d: d.__setitem__("meta", "a string"), "field 'meta'"),
    (lambda d: d.__setitem__("config", [1]), "field 'config'"),
    (lambda d: d["meta"].__setitem__("train_config", [4]), "'train_config' is not a dict"),
    (lambda d: d["meta"]["train_config"].__setitem__("members", "4"), "train_config.members"),
    (lambda d: d["meta"].__setitem__("cov_scale", "0.6"), "'cov_scale'"),
    (lambda d: d["meta"].__setitem__("cov_scale", float("nan")), "'cov_scale'"),
    (lambda d: d["meta"]["cov_calibration"].pop("level"), "'cov_calibration' is invalid"),
    (lambda d: d["meta"]["cov_calibration"].__setitem__("level", float("nan")),
     "'cov_calibration' is invalid"),
    (lambda d: d["meta"]["cov_calibration"].__setitem__("scales", "big"),
     "'cov_calibration' is invalid"),
    (lambda d: d["meta"]["cov_calibration"].__setitem__(
        "scales", [r[:10] for r in d["meta"]["cov_calibration"]["scales"]]), "has 10 steps"),
    (lambda d: d["config"].__setitem__("hidden", 2 ** 30), "invalid config"),
    (lambda d: d["config"].__setitem__("modes", 6.5), "invalid config"),
    (lambda d: [v.fill_(float("nan")) for m in d["members"] for v in m.values()
                if v.is_floating_point()], "non-finite weights"),
    (lambda d: [m.__setitem__(k, v.long()) for m in d["members"]  # (issue 45: was cast)
                for k, v in list(m.items())[:1]], "the network's is torch.float32"),
])
def test_checkpoints_against_their_schema(tmp_path, capsys, change, says):
    from models.checkpoint import read_checkpoint
    from phmcts.wiring.adapters import DEFAULT_CHECKPOINT
    doc = {k: v for k, v in read_checkpoint(DEFAULT_CHECKPOINT).items() if k != "net_config"}
    change(doc)
    path = _checkpoint(tmp_path, doc)
    _bad(["plan", "--heuristic", "learned", "--checkpoint", path, "--iterations", "100"],
         capsys, "bad.pt", says)


class _Evil:
    def __reduce__(self):
        return (print, ("unpickled!",))


def test_a_raw_pickle_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "evil.pt"
    path.write_bytes(pickle.dumps({"format": "phmcts-ensemble", "x": _Evil()}))
    line = _bad(["plan", "--heuristic", "learned", "--checkpoint", path, "--iterations",
                 "100"], capsys, "evil.pt")
    assert "unpickled!" not in line


def test_outputs_are_checked_before_any_work(tmp_path, capsys):
    plan = ["plan", "--iterations", "100"]
    _bad([*plan, "--plot", tmp_path / "out.xyz"], capsys, "out.xyz", ".png")
    folder = tmp_path / "a_folder.png"
    folder.mkdir()
    _bad([*plan, "--plot", folder], capsys, "is a folder")
    assert list(tmp_path.glob(".*")) == []  # no temporary file left
    blocker = tmp_path / "file"
    blocker.write_text("x")
    _bad([*plan, "--plot", blocker / "under.png"], capsys, "is a file, not a folder")
    _bad(["show", "--out", blocker / "x.png"], capsys, "is a file, not a folder")
    _bad(["simulate", "--synthetic", "--setting", "both-egoistic", "--animate",
          tmp_path / "a.png"], capsys, ".gif or .mp4")
    _bad(["experiment", "merge", tmp_path, "--out", blocker / "m"], capsys,
         "is a file, not a folder")


@pytest.mark.parametrize("value, says", [("1e30", "expected a whole number"),
                                         ("100000000000", "at most 10,000,000")])
def test_budgets_beyond_memory(capsys, value, says):
    _bad(["plan", "--iterations", value], capsys, says)
    _bad(["simulate", "--synthetic", "--setting", "both-egoistic", "--iterations", value],
         capsys, says)


@pytest.mark.parametrize("flag, value", [("--temperature", "0"), ("--temperature", "-1"),
                                         ("--lapse", "1"), ("--lapse", "-0.1"),
                                         ("--pool-width", "-0.1"), ("--pool-width", "nan")])
def test_the_opponent_models_law_switches_in_range(root, tmp_path, capsys, flag, value):
    """``experiment opponent-model`` runs its loops with the law it is given: a law out
    of range is bad input, found before any data is read or any output written."""
    out = tmp_path / "om"
    _bad(["experiment", "opponent-model", "--data-root", str(root), "--scenario", SCEN,
          "--out", str(out), flag, value], capsys, "temperature > 0, pool_width >= 0 and 0 <= lapse < 1")
    assert not out.exists()


@pytest.mark.parametrize("args, says", [
    (["--plot", ""], "--plot is empty"),
    (["--plot="], "--plot is empty"),
    (["--json", "--seed", ""], "--seed is empty"),
])
def test_an_empty_value_is_never_read_as_none(root, capsys, tmp_path, args, says):
    """(issue 30) ``--plot ""`` was ignored with exit 0; ``--files ""`` meant every file."""
    _bad(["plan", "--data-root", root, "--scenario", SCEN, "--file", "0", "--pair", "0",
          *args], capsys, says)
    _bad(["scenes", "--data-root", root, "--scenario", SCEN, "--files", ""], capsys,
         "--files is empty")
    assert not list(tmp_path.glob("*.png"))


def test_two_names_of_one_track_file_and_unbounded_file_lists(root, capsys):
    _bad(["scenes", "--data-root", root, "--scenario", SCEN, "--files", "0-99999999999"],
         capsys, "at most 99,999")
    shutil.copy(_csv(root), _csv(root).with_name("vehicle_tracks_0000.csv"))
    _bad(["scenes", "--data-root", root, "--scenario", SCEN], capsys,
         "vehicle_tracks_000.csv and vehicle_tracks_0000.csv", "both track file 000")


def test_a_track_file_that_is_a_pipe_or_a_device(root, capsys, tmp_path):
    """(issue 30) a FIFO hung forever, a link to /dev/zero grew past 3 GB."""
    import os
    csv = _csv(root)
    csv.unlink()
    os.mkfifo(tmp_path / "pipe")
    csv.symlink_to(tmp_path / "pipe")
    _bad(["scenes", "--data-root", root, "--scenario", SCEN], capsys, "not a regular file")
    csv.unlink()
    csv.symlink_to("/dev/zero")
    _bad(["scenes", "--data-root", root, "--scenario", SCEN], capsys, "not a regular file")


def test_writes_that_fail_are_one_line(root, capsys, tmp_path):
    """(issue 30) a name too long, and --json on a full device: exit 2, one line."""
    import subprocess
    import sys
    args = ["plan", "--data-root", root, "--scenario", SCEN, "--file", "0", "--pair", "0"]
    _bad(args + ["--plot", tmp_path / ("x" * 300 + ".png")], capsys, "at most 239 bytes")
    assert not list(tmp_path.glob("x*"))
    with open("/dev/full", "w") as full:
        out = subprocess.run([sys.executable, "-m", "phmcts.commands.cli", *map(str, args), "--json",
                              "--iterations", "100"], stdout=full, stderr=subprocess.PIPE,
                             text=True)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert "No space left on device: standard output" in lines[0]


@pytest.mark.parametrize("args, says", [
    (["experiment", "search", "--scenario", SCEN, "--seeds", "1000000000", "--out", "o"],
     "--seeds: at most 1,000"),
    (["bench-predictor", "--batch", "1000000000"], "--batch: at most 4,096"),
    (["bench-predictor", "--batch", "65536"], "--batch: at most 4,096"),
])
def test_counts_are_bounded_before_they_are_allocated(capsys, args, says):
    """(issue 30) --seeds 1e9 and --batch 1e9 grew past 3 GB (MemoryError, exit 1)."""
    _bad(args, capsys, says)


@pytest.mark.parametrize("address, says", [
    ("garbage", "expected auto, host:port or ray://host:port"),
    ("ray://127.0.0.1:1", "nothing answers at 127.0.0.1:1"),
])
def test_a_ray_address_is_checked_before_any_output(root, capsys, tmp_path, address, says):
    """(issue 30) `garbage` exited 1, an address with nothing there hung; both left
    their --out folder behind."""
    _bad(["experiment", "search", "--data-root", root, "--scenario", SCEN, "--split", "all",
          "--pairs", "1", "--quick", "--backend", "ray", "--address", address,
          "--out", tmp_path / "o"], capsys, says)
    assert not (tmp_path / "o").exists()


def test_another_scenes_map_does_not_fit_the_tracks(interaction_root, tmp_path, capsys):
    """(issue 30) EP's map was accepted for FT's tracks (a fifth of their positions on its
    lanelets); the file's own map puts 97% or more on them."""
    from data.maps import lane_share, load_map
    from data.tracks import load_tracks
    scen, tracks = "DR_USA_Roundabout_FT", "vehicle_tracks_000.csv"
    real = interaction_root / "recorded_trackfiles" / scen / tracks
    (tmp_path / "maps").mkdir()
    shutil.copy(interaction_root / "maps" / "DR_USA_Roundabout_EP.osm",
                tmp_path / "maps" / f"{scen}.osm")
    (tmp_path / "recorded_trackfiles" / scen).mkdir(parents=True)
    (tmp_path / "recorded_trackfiles" / scen / tracks).symlink_to(real)
    _bad(["scenes", "--data-root", tmp_path, "--scenario", scen], capsys,
         "does not fit", "% of its positions lie on the map's lanelets")
    t = load_tracks(real)
    own = lane_share(load_map(interaction_root / "maps" / f"{scen}.osm"),
                     np.stack([t.columns["x"], t.columns["y"]], 1))
    assert own >= 0.97


@pytest.mark.parametrize("value", ["north", "nan", "1e400", "95"])
def test_a_map_node_without_a_coordinate(root, capsys, value):
    """(issue 30) a non-numeric ``lat`` was read as 0 by lanelet2, and the run went on."""
    text = _osm(root).read_text()
    _osm(root).write_text(re.sub(r'lat="([-\d.]+)"', f'lat="{value}"', text, count=1))
    _bad(_scenes(root), capsys, "SYN_Roundabout.osm: node", f"lat='{value}'")


def test_a_map_node_id_given_twice(root, capsys):
    """(issue 45) a duplicated node id was accepted: lanelet2 keeps one of the two."""
    text = _osm(root).read_text()
    first = re.search(r'<node id="(-?\d+)"', text).group(1)
    second = re.findall(r'<node id="(-?\d+)"', text)[1]
    _osm(root).write_text(text.replace(f'<node id="{second}"', f'<node id="{first}"', 1))
    _bad(_scenes(root), capsys, "SYN_Roundabout.osm: two nodes have id")


def _full_disk(real):
    """A writer that puts a few bytes down, then fails as a full disk does."""
    import errno

    def write(self, target, *a, **kw):
        with open(target, "wb") as f:
            f.write(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device")
    return write


def _leftovers(folder):
    return sorted(p.name for p in folder.rglob("*") if ".tmp" in p.name)


def test_a_write_that_fails_leaves_nothing_behind(root, capsys, tmp_path, monkeypatch):
    """(issue 30) a full disk while writing a figure, results.json, a synth track file
    or the demo's folder: exit 2 naming the file asked for, no partial or temporary file,
    no folder the command made."""
    import matplotlib.figure
    import pandas as pd
    plot = tmp_path / "figs" / "plan.png"
    with monkeypatch.context() as m:
        m.setattr(matplotlib.figure.Figure, "savefig", _full_disk(None))
        _bad(["plan", "--data-root", root, "--scenario", SCEN, "--file", "0", "--pair", "0",
              "--iterations", "200", "--plot", plot], capsys, "No space left", "plan.png")
    assert not plot.exists() and _leftovers(tmp_path) == []
    out = tmp_path / "exp"
    from pathlib import Path
    real_write_text = Path.write_text

    def failing(self, text, *a, **kw):
        if self.name.endswith(".json"):
            return _full_disk(None)(None, self)
        return real_write_text(self, text, *a, **kw)
    with monkeypatch.context() as m:
        m.setattr(Path, "write_text", failing)
        _bad(["experiment", "search", "--data-root", root, "--scenario", SCEN, "--split",
              "all", "--pairs", "1", "--seeds", "1", "--methods", "mcts", "--iterations",
              "100", "--out", out],
             capsys, "No space left", "results.json")
    assert not (out / "results.json").exists() and _leftovers(out) == []
    assert (out / "journal.jsonl").exists()  # kept: --resume takes the finished jobs
    with monkeypatch.context() as m:
        m.setattr(pd.DataFrame, "to_csv", _full_disk(None))
        _bad(["synth", "--out", tmp_path / "syn"], capsys, "No space left", "vehicle_tracks")
    assert not (tmp_path / "syn").exists()
    import phmcts.commands.demo
    with monkeypatch.context() as m:
        m.setattr(phmcts.commands.demo.adapters, "learned_prediction", lambda *a: _full_disk(None)(
            None, tmp_path / "demo" / "x"))
        _bad(["demo", "--out", tmp_path / "demo"], capsys, "No space left")
    assert not (tmp_path / "demo").exists()


def test_write_atomic_names_the_file_and_keeps_the_old_one(tmp_path):
    from data.outputs import write_atomic
    target = tmp_path / "ckpt.pt"
    target.write_bytes(b"the old checkpoint")
    with pytest.raises(OSError) as e:
        write_atomic(target, lambda tmp: _full_disk(None)(None, tmp))
    assert e.value.filename == str(target) and "No space" in e.value.strerror
    assert target.read_bytes() == b"the old checkpoint" and _leftovers(tmp_path) == []


def test_an_error_after_blank_lines_names_its_own_line(root, capsys):
    """(issue 30) the parser skips blank lines; the message still names the file's line."""
    _set_cell(root, 9, "vx", "fast")
    rows = _csv(root).read_text().splitlines()
    rows[3:3] = ["", "   "]  # two blank lines before the bad cell: it moves to line 11
    _csv(root).write_text("\n".join(rows) + "\n")
    _bad(_scenes(root), capsys, "line 11", "'vx'", "'fast'")
    _set_cell(root, 11, "vx", "1e9")
    _bad(_scenes(root), capsys, "line 11", "'vx'")


def test_a_map_link_to_nothing_is_an_error_not_no_map(root, capsys, tmp_path):
    osm = _osm(root)
    osm.unlink()
    osm.symlink_to(tmp_path / "gone.osm")
    _bad(_scenes(root), capsys, "link to nothing")
    osm.unlink()
    osm.symlink_to(osm)  # a loop
    _bad(_scenes(root), capsys, "link to nothing")


def test_a_validation_list_that_is_not_utf8(root, capsys):
    from data.dataset import VAL_LIST_NAME
    val = root / "recorded_trackfiles" / VAL_LIST_NAME
    val.write_bytes(b"SYN_Roundabout\nvehicle_tracks_000\n\xff\xfe\n")
    _bad(["experiment", "search", "--data-root", root, "--scenario", SCEN, "--out",
          root / "o"], capsys, "line 3: not UTF-8 text")


def test_train_and_evaluate_refuse_another_scenes_map(interaction_root, tmp_path, capsys):
    """(issue 45) `train` and `evaluate` took EP's map for FT's tracks with exit 0 (the
    other commands refused it)."""
    scen, tracks = "DR_USA_Roundabout_FT", "vehicle_tracks_000.csv"
    (tmp_path / "maps").mkdir()
    shutil.copy(interaction_root / "maps" / "DR_USA_Roundabout_EP.osm",
                tmp_path / "maps" / f"{scen}.osm")
    (tmp_path / "recorded_trackfiles" / scen).mkdir(parents=True)
    for k in range(2):  # one to train on, one to validate on
        (tmp_path / "recorded_trackfiles" / scen / f"vehicle_tracks_00{k}.csv").symlink_to(
            interaction_root / "recorded_trackfiles" / scen / tracks)
    (tmp_path / "recorded_trackfiles" / "validation-set-list_INTERACTION-dataset_v1.txt"
     ).write_text(f"{scen}\nvehicle_tracks_001\n")
    _bad(["train", "--data-root", tmp_path, "--scenario", scen, "--out", tmp_path / "t.pt",
          "--cache-dir", tmp_path / "c", "--members", "1", "--epochs", "1"], capsys,
         "does not fit")
    from phmcts.wiring.adapters import DEFAULT_CHECKPOINT
    _bad(["evaluate", "--data-root", tmp_path, "--scenario", scen, "--checkpoint",
          DEFAULT_CHECKPOINT, "--cache-dir", tmp_path / "c"], capsys, "does not fit")
    assert not (tmp_path / "t.pt").exists()
