"""The command line: outputs, and exit code 2 with one stderr line for every bad input."""

import json
import subprocess
import sys

import pytest

from phmcts.commands.cli import main


def _run(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_scenes_json_on_the_synthetic_dataset(synthetic_root, capsys):
    code, out, _ = _run(["scenes", "--data-root", str(synthetic_root), "--scenario",
                         "SYN_Roundabout", "--json"], capsys)
    assert code == 0
    doc = json.loads(out)
    assert doc["scenario"] == "SYN_Roundabout"
    (p,) = doc["pairs"]
    assert set(p) >= {"file", "ego_id", "opponent_id", "frame", "interaction_point", "leader",
                      "ego_distance_m", "opponent_distance_m"}
    assert p["leader"] == "ego" and len(p["interaction_point"]) == 2


def test_scenes_table(synthetic_root, capsys):
    code, out, _ = _run(["scenes", "--data-root", str(synthetic_root), "--scenario",
                         "SYN_Roundabout", "--files", "0"], capsys)
    assert code == 0 and out.startswith("1 pairs in SYN_Roundabout")


def test_show_and_synth_and_demo(tmp_path, capsys):
    code, _, _ = _run(["synth", "--out", str(tmp_path / "syn"), "--seed", "3"], capsys)
    assert code == 0
    png = tmp_path / "scene.png"
    code, _, _ = _run(["show", "--data-root", str(tmp_path / "syn"), "--scenario",
                       "SYN_Roundabout", "--file", "0", "--pair", "0", "--out", str(png)],
                      capsys)
    assert code == 0 and png.stat().st_size > 10_000
    code, out, _ = _run(["show", "--out", str(tmp_path / "s2.png")], capsys)  # synthetic
    assert code == 0
    code, out, _ = _run(["demo", "--out", str(tmp_path / "demo"), "--json"], capsys)
    assert code == 0
    doc = json.loads(out)
    assert doc["pair"]["ego_id"] == 1 and set(doc["plans"]) == {"ph-mcts", "mcts"}
    assert len(list((tmp_path / "demo").glob("*.png"))) == 5
    assert (tmp_path / "demo" / "closed_loop.gif").read_bytes()[:3] == b"GIF"
    assert doc["closed_loop"]["collision"] is False
    assert all(p["safe"] and len(p["ego_actions"]) == 5 for p in doc["plans"].values())
    for p in doc["plans"].values():  # scored as the game scores a plan, beside its own R
        assert len(p["opponent_best_response_actions"]) == 5
        assert f"value against the best response {p['ego_value_vs_best_response']:.3f}" \
            in doc["text"]


@pytest.fixture()
def bad_csv_root(tmp_path, synthetic_scene):
    synthetic_scene.write(tmp_path)
    csv = tmp_path / "recorded_trackfiles" / "SYN_Roundabout" / "vehicle_tracks_000.csv"
    lines = csv.read_text().splitlines()
    lines[5] = lines[5].replace(",car,", ",car,oops,", 1).rsplit(",", 1)[0]
    csv.write_text("\n".join(lines) + "\n")
    return tmp_path


def _bad_cases(synthetic_root, bad_csv_root, tmp_path):
    root, bad = str(synthetic_root), str(bad_csv_root)
    empty = tmp_path / "empty"
    empty.mkdir()
    return {
        "missing root": (["scenes", "--data-root", str(tmp_path / "x"), "--scenario", "S"],
                         "not a folder"),
        "not a dataset": (["scenes", "--data-root", str(empty), "--scenario", "S"],
                          "release layout"),
        "unknown scenario": (["scenes", "--data-root", root, "--scenario", "Nope"],
                             "unknown scenario 'Nope'"),
        "missing file": (["scenes", "--data-root", root, "--scenario", "SYN_Roundabout",
                          "--files", "4"], "no vehicle_tracks_004.csv"),
        "bad file list": (["scenes", "--data-root", root, "--scenario", "SYN_Roundabout",
                           "--files", "a"], "bad file list"),
        "malformed csv": (["scenes", "--data-root", bad, "--scenario", "SYN_Roundabout"],
                          "vehicle_tracks_000.csv, line 6, column 'x'"),
        "no scenario": (["scenes", "--data-root", root], "--scenario is required"),
        "bad flag value": (["show", "--pair", "x", "--out", "a.png"], "--pair"),
        "negative value": (["show", "--pair", "-1", "--out", "a.png"], ">= 0"),
        "pair out of range": (["show", "--pair", "5", "--out", str(tmp_path / "a.png")],
                              "out of range"),
        "unknown flag": (["scenes", "--data-root", root, "--scenario", "SYN_Roundabout",
                          "--frobnicate"], "unrecognized arguments"),
        "unknown command": (["fly"], "invalid choice"),
        "bad choice": (["scenes", "--data-root", root, "--scenario", "SYN_Roundabout",
                        "--ego-role", "boss"], "invalid choice"),
    }


@pytest.mark.parametrize("case", ["missing root", "not a dataset", "unknown scenario",
                                  "missing file", "bad file list", "malformed csv",
                                  "no scenario", "bad flag value", "negative value",
                                  "pair out of range", "unknown flag", "unknown command",
                                  "bad choice"])
def test_bad_input_exits_2_with_one_line(case, synthetic_root, bad_csv_root, tmp_path,
                                         capsys):
    args, expected = _bad_cases(synthetic_root, bad_csv_root, tmp_path)[case]
    code, out, err = _run(args, capsys)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("phmcts")
    assert expected in lines[0] and "Traceback" not in err
    assert not (tmp_path / "a.png").exists()  # nothing half-written


def test_console_script_entry_point(tmp_path):
    r = subprocess.run([sys.executable, "-m", "phmcts.commands.cli", "scenes", "--data-root",
                        str(tmp_path / "none"), "--scenario", "S"], capture_output=True,
                       text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_real_scenes_json(interaction_root, capsys):
    code, out, _ = _run(["scenes", "--data-root", str(interaction_root), "--scenario",
                         "DR_USA_Roundabout_FT", "--files", "0", "--json"], capsys)
    assert code == 0
    assert len(json.loads(out)["pairs"]) >= 20


def test_plan_json_and_plot_on_the_synthetic_scene(tmp_path, capsys):
    png = tmp_path / "plan.png"
    code, out, _ = _run(["plan", "--method", "ph-mcts", "--heuristic", "noisy-gt",
                         "--iterations", "3000", "--seed", "1", "--json", "--plot", str(png)],
                        capsys)
    assert code == 0 and png.stat().st_size > 10_000
    doc = json.loads(out)
    assert set(doc) == {"method", "heuristic", "iterations", "seed", "ego_actions",
                        "opponent_actions", "ego_reward", "opponent_reward", "safe",
                        "max_depth", "nodes", "visits_by_layer", "wall_time_s", "rounds",
                        "converged", "ego_value_vs_best_response", "opponent_best_response_value",
                        "opponent_best_response_actions", "solo_optimum_ego",
                        "solo_optimum_opponent", "joint_optimum", "interaction_gain",
                        "traffic", "traffic_near"}
    assert doc["traffic"] == 0  # the embedded scene holds just the pair
    assert len(doc["opponent_best_response_actions"]) == 5
    # the follower's best answer is at least as good for it as the plan's own opponent
    # actions (the replies of a safe plan; both gammas 0.5 here, so one reward for both)
    assert doc["opponent_best_response_value"] >= doc["opponent_reward"] - 1e-6
    assert len(doc["ego_actions"]) == 5 and doc["iterations"] == 3000
    assert all(len(v) == 2 for v in doc["visits_by_layer"])
    code, out2, _ = _run(["plan", "--iterations", "3000", "--seed", "1", "--json"], capsys)
    assert json.loads(out2)["ego_actions"] == doc["ego_actions"]  # deterministic
    for method in ("mcts", "ibr"):
        code, out, _ = _run(["plan", "--method", method, "--iterations", "2000", "--json"],
                            capsys)
        assert code == 0 and json.loads(out)["method"] == method


def test_bench_json(capsys):
    code, out, _ = _run(["bench", "--iterations", "2000", "--repeats", "3", "--json"], capsys)
    doc = json.loads(out)
    assert code == 0 and set(doc) == {"iterations", "repeats", "iterations_per_s",
                                      "plan_ms_median", "plan_ms_p99", "environment"}
    assert doc["iterations_per_s"] > 0 and doc["plan_ms_p99"] >= doc["plan_ms_median"]
    env = doc["environment"]  # issue 45: what the figure was measured on
    assert env["packages"]["numba"] and env["packages"]["numpy"] and env["cpu"]
    assert isinstance(env["numpy_simd"], list) and env["numba_cpu"]


def test_version_prints_the_environment(capsys, monkeypatch):
    """``phmcts --version``: the version, the packages the results depend on, the CPU and
    the CPU settings that change the machine code (issue 45)."""
    monkeypatch.setenv("NUMBA_CPU_NAME", "generic")
    code, out, err = _run(["--version"], capsys)
    assert code == 0 and not err
    lines = out.splitlines()
    assert lines[0].startswith("phmcts ")
    assert "numba_cpu: generic" in out and "NUMBA_CPU_NAME=generic" in out
    for name in ("numpy", "numba", "llvmlite", "torch", "lanelet2", "pandas"):
        assert f" {name} " in lines[-1]


@pytest.mark.parametrize("args, expected", [
    (["plan", "--gamma-ego", "1.5"], "gamma must be in [0, 1]"),
    (["plan", "--ego", "1"], "all of --ego ID --opponent ID --frame FR"),
    (["plan", "--ego", "1", "--opponent", "2", "--frame", "5000"], "not observed"),
    (["plan", "--method", "ibr", "--plot", "x.png"], "joint tree"),
    (["plan", "--iterations", "0"], ">= 1"),
    (["plan", "--heuristic", "psychic"], "invalid choice"),
])
def test_plan_bad_input(args, expected, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(args, capsys)
    assert code == 2 and out == "" and expected in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_plan_real_pair_by_ids(interaction_root, capsys):
    code, out, _ = _run(["scenes", "--data-root", str(interaction_root), "--scenario",
                         "DR_USA_Roundabout_FT", "--files", "0", "--json"], capsys)
    p = json.loads(out)["pairs"][0]
    code, out, _ = _run(["plan", "--data-root", str(interaction_root), "--scenario",
                         "DR_USA_Roundabout_FT", "--file", "0", "--ego", str(p["ego_id"]),
                         "--opponent", str(p["opponent_id"]), "--frame", str(p["frame"]),
                         "--iterations", "5000", "--json"], capsys)
    assert code == 0 and json.loads(out)["safe"]


def test_simulate_json_plot_and_animation_headless(tmp_path, capsys):
    png, gif = tmp_path / "cl.png", tmp_path / "cl.gif"
    code, out, _ = _run(["simulate", "--synthetic", "--setting", "courteous-ego",
                         "--heuristic", "noisy-gt", "--iterations", "1000", "--duration", "1",
                         "--json", "--plot", str(png), "--animate", str(gif)], capsys)
    assert code == 0
    doc = json.loads(out)
    assert {"gamma_ego", "gamma_opponent", "collision", "min_distance_m", "first_through",
            "gamma_estimate", "converged_at_s", "steps", "wall_time_s"} <= set(doc)
    assert doc["steps"] == 10 and len(doc["gamma_estimate"]) == 11
    assert doc["joint"]["inferred"] is None  # 1 s is shorter than the 2.5 s horizon
    for name in ("ego_step_ms", "opponent_step_ms", "inference_ms"):
        assert 0 < doc["timing"][name]["median"] <= doc["timing"][name]["p99"]
    assert (doc["gamma_ego"], doc["gamma_opponent"]) == (0.2, 0.9)
    assert png.stat().st_size > 10_000 and gif.read_bytes()[:3] == b"GIF"


def test_simulate_synthetic_infers_an_egoistic_opponent(capsys):
    """Search-based inference at the full budget: the courteous ego's egoistic opponent
    (gamma 0.9) is within 0.1 by 1.5 s and stays there (measured, seeds 0-4, 8 s, with
    the turns' speed limit: from 0.7 s in seeds 0-3, 6.9 s in seed 4; the both-egoistic
    opponent's 0.8 only from 2.2-6.0 s in 4 of 5: docs/results, *Turns*)."""
    code, out, _ = _run(["simulate", "--synthetic", "--setting", "courteous-ego", "--duration",
                         "2.0", "--json"], capsys)
    doc = json.loads(out)
    assert code == 0 and doc["converged_at_s"] is not None and doc["converged_at_s"] <= 1.5


def test_contested_synthetic_scene():
    from data.mining import constant_velocity_gap_s
    from phmcts.wiring import sources
    for seed in range(4):
        fd = sources.synthetic_file(seed, contested=True)
        (pair,) = sources.mined(fd)
        assert abs(constant_velocity_gap_s(pair, fd.tracks)) <= 0.15


@pytest.mark.parametrize("setting, first", [("courteous-ego", "opponent"),
                                            ("courteous-opponent", "ego"),
                                            ("both-egoistic", "ego")])
def test_simulate_synthetic_gives_the_papers_order(setting, first, capsys):
    """On the contested synthetic merge, a courteous driver lets the other go first, and
    of two egoists the more egoistic ego goes first (measured at 30,000 iterations, 8 s,
    seeds 0-4, all 15 runs: docs/results, *Turns*; without the turns' speed limit the
    both-egoistic order was a knife edge, the opponent first in 4 of 5), and every car
    takes its turns within the game's 4 m/s^2 (1% over allowed: the game reads its
    curvature at 0.25 m samples, this at the cars' positions)."""
    code, out, _ = _run(["simulate", "--synthetic", "--setting", setting, "--iterations",
                         "10000", "--duration", "5", "--json"], capsys)
    doc = json.loads(out)
    assert code == 0 and doc["collision"] is False
    assert doc["first_through"] == first
    assert doc["max_lateral_accel_mps2"] <= 4.0 * 1.01


@pytest.mark.parametrize("args, expected", [
    (["simulate", "--synthetic"], "give --setting NAME"),
    (["simulate", "--synthetic", "--setting", "both-egoistic", "--gamma-ego", "0.5"],
     "not both"),
    (["simulate", "--synthetic", "--gamma-ego", "2", "--gamma-opponent", "0.5"], "gamma"),
    (["simulate", "--synthetic", "--setting", "both-egoistic", "--animate", "a.avi"], ".gif"),
])
def test_simulate_bad_input(args, expected, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(args, capsys)
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_simulate_contested_start_is_the_experiments():
    import argparse

    from data.contest import ContestConfig, free_drive_gap_s
    from phmcts.commands.sim_cmds import _sim_scene
    args = dict(synthetic=True, data_root=None, scenario=None, file=0, pair=0)
    fd, plain = _sim_scene(argparse.Namespace(contested=False, **args))
    _, scene = _sim_scene(argparse.Namespace(contested=True, **args))
    assert plain.pair.frame - 30 <= scene.pair.frame <= plain.pair.frame
    gap = free_drive_gap_s(scene.pair, fd.tracks, scene.speed_limit_mps)
    assert abs(gap) <= ContestConfig.max_gap_s


def test_an_internal_error_is_one_line_naming_its_traceback(monkeypatch, capsys):
    """A bug (not bad input): exit 1, one line saying so and where the traceback went;
    --debug (anywhere on the line) prints the traceback instead."""
    import re
    from pathlib import Path

    from phmcts.commands import cli

    def broken(args):
        raise ZeroDivisionError("division by zero in a test")

    monkeypatch.setattr(cli, "_cmd_synth", broken)
    code, out, err = _run(["synth", "--out", "x"], capsys)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "internal error (a bug" in lines[0]
    trace = Path(re.search(r"traceback in (\S+)$", lines[0]).group(1))
    assert "ZeroDivisionError: division by zero in a test" in trace.read_text()
    trace.unlink()
    code, out, err = _run(["synth", "--out", "x", "--debug"], capsys)
    assert code == 1 and "Traceback (most recent call last)" in err


def test_library_warnings_add_no_stderr_lines(monkeypatch, capsys):
    import warnings

    from phmcts.commands import cli

    def noisy(args):
        warnings.warn("overflow encountered in a library", RuntimeWarning)
        print("done")
        return 0

    monkeypatch.setattr(cli, "_cmd_synth", noisy)
    code, out, err = _run(["synth", "--out", "x"], capsys)
    assert code == 0 and out.strip() == "done" and err == ""


def test_info_reads_the_map(synthetic_root, tmp_path, capsys):
    """(issue 45) `info` said "map yes" for a truncated map; it loads the map now."""
    import shutil
    root = tmp_path / "r"
    shutil.copytree(synthetic_root, root)
    osm = root / "maps" / "SYN_Roundabout.osm"
    osm.write_bytes(osm.read_bytes()[:3000])
    code, out, _ = _run(["info", "--data-root", str(root), "--json"], capsys)
    row = json.loads(out)["scenarios"][0]
    assert code == 0 and row["map"] is False and "not well-formed XML" in row["map_error"]
    code, out, _ = _run(["info", "--data-root", str(synthetic_root)], capsys)
    assert "map yes" in out


def test_an_unwritable_matplotlib_home_gets_a_temporary_one(tmp_path, monkeypatch):
    """(issue 45) a read-only home: matplotlib's two warning lines broke the one-line
    error; the CLI points it at a temporary folder first."""
    from phmcts.commands.cli import matplotlib_home
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    monkeypatch.delenv("MPLCONFIGDIR", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(blocker))
    matplotlib_home()
    import os
    assert os.environ["MPLCONFIGDIR"] and os.path.isdir(os.environ["MPLCONFIGDIR"])
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    monkeypatch.delenv("MPLCONFIGDIR")
    matplotlib_home()
    assert "MPLCONFIGDIR" not in os.environ
