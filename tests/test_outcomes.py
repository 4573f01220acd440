"""What each driver achieved in a loop (issue 44): the outcome module by hand, the belief
modes of the loop, and `experiment inference-value` end to end."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from data.refpath import path_from_positions
from phmcts.commands.cli import main
from planner.game.config import PlannerConfig
from planner.game.game import Agent
from planner.loop.outcomes import agent_outcomes, min_ttc_s, overlap, pair_outcome


def _straight(y: float = 0.0):
    return path_from_positions(np.stack([np.linspace(0, 100, 201), np.full(201, y)], 1))


def _res(s, v, a, xy, heading, s_ip=(50.0, 50.0), dt=0.1):
    n = len(s)
    return SimpleNamespace(
        t=np.arange(n) * dt, s=np.asarray(s, float), v=np.asarray(v, float),
        a=np.asarray(a, float), xy=np.asarray(xy, float), heading=np.asarray(heading, float),
        s_ip=s_ip, traffic_xy=np.zeros((n, 0, 2)), traffic_heading=np.zeros((n, 0)),
        traffic_ids=np.zeros(0, int), traffic_size=np.zeros((0, 2)), traffic_outcome={})


def test_realised_reward_is_the_games_features_over_what_was_driven():
    """Two cars cruising at 10 m/s with a = 0 for 1 s: each 0.1 s step earns the game's
    comfort 1 and progress 1 - exp(-0.02 * 100), weighted by 0.1 / 0.5; the rewards mix
    the egoisms by the true gammas."""
    n = 11
    s = np.stack([np.arange(n) * 1.0, np.arange(n) * 1.0], 1)
    v = np.full((n, 2), 10.0)
    xy = np.stack([np.stack([s[:, 0], np.zeros(n)], 1),
                   np.stack([s[:, 1], np.full(n, 50.0)], 1)], 1)
    res = _res(s, v, np.zeros((n, 2)), xy, np.zeros((n, 2)))
    agents = (Agent(_straight(), 0, 10, 4.5, 1.8, 1.0, 15), Agent(_straight(50), 0, 10, 4.5, 1.8,
                                                                0.0, 15))
    per_step = 0.2 * (1.0 + 1.0 - math.exp(-2.0))
    out = pair_outcome(res, agents, PlannerConfig(), 0.1)
    assert out["ego_egoism"] == pytest.approx(10 * per_step, abs=1e-4)
    assert out["welfare"] == pytest.approx(20 * per_step, abs=1e-3)
    assert out["ego_realised_reward"] == pytest.approx(10 * per_step, abs=1e-4)  # gamma 1
    assert out["opponent_realised_reward"] == pytest.approx(10 * per_step, abs=1e-4)  # 0: ego's
    assert out["ego_progress_m"] == 10.0 and out["ego_time_to_clear_s"] is None
    assert out["ego_max_abs_jerk"] == 0 and out["collisions"] == 0 and out["min_ttc_s"] is None


def test_comfort_clearing_and_jerk_by_hand():
    """Comfort is read off the speeds, as the recorded humans' is: the ego's command of
    -3 m/s^2 at rest in the last step moved nothing, and counts as 0."""
    n = 7
    a = np.array([[0, 0], [1, 0], [1, 0], [-2, 0], [0, 0], [-3, 0], [0, 0]], float)
    v = np.stack([np.array([1.0, 1.0, 1.1, 1.2, 1.0, 0.0, 0.0]), np.ones(n)], 1)
    a[4, 0] = -10.0  # (1.0 -> 0.0 in one step)
    s = np.stack([np.array([46.0, 47, 48, 49, 53, 60, 60]), np.zeros(n)], 1)
    xy = np.stack([np.stack([s[:, 0], np.zeros(n)], 1), np.stack([np.zeros(n), np.full(n, 40.)],
                                                                  1)], 1)
    res = _res(s, v, a, xy, np.zeros((n, 2)))
    agents = (Agent(_straight(), 46, 1, 4.0, 1.8, 0.5, 15), Agent(_straight(40), 0, 1, 4.5, 1.8,
                                                                0.5, 15))
    ego = agent_outcomes(res, agents, PlannerConfig(), 0.1)[0]
    assert ego["time_to_clear_s"] == 0.4  # s - 2 >= 50 first at s = 53 (step 4, 0.4 s)
    assert ego["max_abs_accel"] == 10.0  # achieved a: 0, 1, 1, -2, -10, 0 (not -3: at rest)
    assert ego["rms_accel"] == pytest.approx(math.sqrt(106 / 6), abs=1e-4)
    assert ego["max_abs_jerk"] == pytest.approx(100.0)  # -10 -> 0 in 0.1 s
    assert ego["rms_jerk"] == pytest.approx(
        math.sqrt((100 + 0 + 900 + 6400 + 10000) / 5), abs=1e-3)


def test_the_executor_limits_the_egos_jerk(capsys):
    """``--jerk-limit J``: the ego's applied acceleration moves by at most J * 0.1 a step
    from the one it achieved, so its jerk stays within J; without it the first actions
    switch in one step; the opponent is never limited."""
    from planner.loop.skeleton import LoopParts
    parts = LoopParts()
    parts.sim = SimpleNamespace(jerk_limit=2.0, sim_dt=0.1)
    parts.rec, parts.vmax = SimpleNamespace(rec={"v": []}), [15.0, 15.0]
    st = np.array([[0.0, 5.0], [0.0, 5.0]])

    def at(*speeds):  # the ego's recorded speeds up to this step, as the loop records them
        for v in speeds:
            st[0, 1] = v
            parts.rec.rec["v"].append(st[:, 1].copy())
        return st
    assert parts.executed(at(5.0), [-2.0, 2.0]) == [-2.0, 2.0]  # the first step: as planned
    assert parts.executed(at(4.8), [2.0, -3.0]) == [pytest.approx(-1.8), -3.0]  # achieved -2
    st = at(4.8)  # achieved 0, so the next is within 0.2 of it
    assert parts.executed(st, [-2.0, 0.0])[0] == pytest.approx(-0.2)
    assert parts.executed(st, [-3.0, 0.0])[0] == pytest.approx(-0.2)  # the hardest too
    # slow: braking beyond sqrt(2 J v) = 1 could not ease off by rest
    assert parts.executed(at(0.5, 0.25), [-2.0, 0.0])[0] == pytest.approx(-1.0)
    # at the top: sqrt(2 J 0.01) = 0.2 left
    assert parts.executed(at(14.99, 14.99), [2.0, 0.0])[0] == pytest.approx(0.2)
    free = _sim(capsys)
    held = _sim(capsys, "--jerk-limit", "3")
    assert held["jerk_limit"] == 3.0 and free["jerk_limit"] is None
    assert held["ego_max_abs_jerk"] <= 3.0 + 1e-6 < free["ego_max_abs_jerk"]
    assert held["collisions"] == 0
    assert main(["simulate", "--synthetic", "--jerk-limit", "0"]) == 2
    assert "--jerk-limit" in capsys.readouterr().err


def test_time_to_collision_head_on_and_apart():
    half = (2.25, 0.9)
    xy1, xy2 = np.array([[0.0, 0.0]]), np.array([[24.5, 0.0]])
    # closing at 20 m/s with 20 m between the fronts: 1.0 s
    assert min_ttc_s((xy1, [0.0], [10.0], half), (xy2, [math.pi], [10.0], half)) == 1.0
    assert min_ttc_s((xy1, [0.0], [10.0], half), (xy2, [0.0], [10.0], half)) is None  # same way
    assert min_ttc_s((xy1, [0.0], [0.0], half), ([[3.0, 0.0]], [0.0], [0.0], half)) == 0.0
    assert overlap([0, 0], 0.0, half, [0, 1.7], 0.0, half) and \
        not overlap([0, 0], 0.0, half, [0, 1.9], 0.0, half)
    assert not overlap([0, 0], 0.0, half, [np.nan, 0], 0.0, half)


def test_the_array_box_test_answers_as_the_search_s():
    """:func:`planner.loop.outcomes.overlap` is :func:`planner.game.safety.boxes_overlap`
    over arrays: the same answer on 3,000 random pairs of boxes."""
    from planner.game.safety import boxes_overlap
    rng = np.random.default_rng(0)
    n = 3000
    xy1, xy2 = rng.uniform(-5, 5, (n, 2)), rng.uniform(-5, 5, (n, 2))
    h1, h2 = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    half1, half2 = (2.3, 0.9), (2.0, 0.8)
    got = overlap(xy1, h1, half1, xy2, h2, half2)
    want = [boxes_overlap((*xy1[k], h1[k], *half1), (*xy2[k], h2[k], *half2)) for k in range(n)]
    assert 200 < got.sum() < n - 200 and got.tolist() == want


def test_a_crash_from_behind_is_the_follower_s_fault():
    n = 3
    s = np.array([[10.0, 5.0], [10.0, 7.0], [10.0, 9.0]])  # the opponent drives into the ego
    v = np.array([[0.0, 20.0], [0.0, 20.0], [0.0, 20.0]])
    xy = np.stack([np.stack([s[:, 0], np.zeros(n)], 1), np.stack([s[:, 1], np.zeros(n)], 1)], 1)
    res = _res(s, v, np.zeros((n, 2)), xy, np.zeros((n, 2)))
    agents = (Agent(_straight(), 10, 0, 4.5, 1.8, 0.5, 15), Agent(_straight(), 5, 10, 4.5, 1.8,
                                                                0.5, 15))
    out = pair_outcome(res, agents, PlannerConfig(), 0.1)
    assert out["collisions"] == out["opponent_collisions"] == 1
    assert out["at_fault"] == 0 and out["opponent_at_fault"] == 1
    assert out["min_ttc_s"] == 0.0


def _sim(capsys, *extra) -> dict:
    assert main(["simulate", "--synthetic", "--setting", "courteous-opponent", "--duration",
                 "2", "--iterations", "2000", "--heuristic", "noisy-gt", "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_the_belief_modes_of_simulate(capsys):
    """oracle holds the truth, fixed the prior's mean (or --held-gamma), with no inference
    search; infer moves; every mode reports the loop's outcome."""
    infer, oracle, fixed = (_sim(capsys, "--belief", m) for m in ("infer", "oracle", "fixed"))
    held = _sim(capsys, "--belief", "fixed", "--held-gamma", "0.3")
    assert {g for _, g in oracle["gamma_estimate"]} == {0.2}  # courteous-opponent's truth
    assert {g for _, g in fixed["gamma_estimate"]} == {0.5}
    assert {g for _, g in held["gamma_estimate"]} == {0.3}
    assert len({g for _, g in infer["gamma_estimate"]}) > 1
    assert oracle["timing"]["inference_ms"]["p99"] == 0 < infer["timing"]["inference_ms"]["p99"]
    for doc, mode in ((infer, "infer"), (oracle, "oracle"), (fixed, "fixed")):
        assert doc["belief"] == mode and doc["collisions"] == 0
        assert doc["welfare"] == pytest.approx(doc["ego_egoism"] + doc["opponent_egoism"],
                                               abs=2e-4)
        assert 0 < doc["ego_realised_reward"] < 2 * 20 * 0.2  # 20 steps, features <= 2 each


@pytest.mark.parametrize("extra, says", [
    (["--belief", "oracle", "--law", "learned"], "switches of --belief infer"),
    (["--belief", "fixed", "--searches", "candidates"], "switches of --belief infer"),
    (["--belief", "oracle", "--held-gamma", "0.3"], "--held-gamma is the value of --belief fixed"),
    (["--belief", "fixed", "--held-gamma", "1.5"], "--held-gamma must be in [0, 1]"),
    (["--belief", "psychic"], "invalid choice"),
])
def test_belief_flags_that_mean_nothing_exit_2(extra, says, capsys):
    code = main(["simulate", "--synthetic", "--setting", "courteous-opponent", *extra])
    err = capsys.readouterr().err
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1


def test_inference_value_quick(synthetic_dataset, tmp_path):
    out = tmp_path / "iv"
    assert main(["experiment", "inference-value", "--data-root", str(synthetic_dataset),
                 "--scenario", "SYN_Roundabout", "--split", "all", "--quick", "--max-gap", "1.0",
                 "--presets", "courteous-opponent", "--heuristic", "noisy-gt",
                 "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    st, s = doc["settings"], doc["summary"]
    assert st["draws"] == 1 and st["modes"] == ["infer", "oracle", "fixed"]
    assert len(doc["records"]) == st["n_pairs"] * 2 * 3  # (1 preset + 1 draw) x 3 modes
    by = {(r["pair_index"], r["group"], r["mode"]): r for r in doc["records"]}
    for (i, g, m), r in by.items():
        if m == "oracle":
            assert r["final_estimate"] == r["gamma_opponent"]
        if m == "fixed":
            assert r["final_estimate"] == 0.5
        assert r["gamma_opponent"] == by[(i, g, "infer")]["gamma_opponent"]  # paired
    for m in st["modes"]:
        cell = s["modes"][m]["ego_realised_reward"]
        mine = [r["ego_realised_reward"] for r in doc["records"] if r["mode"] == m]
        assert cell["n"] == len(mine) and cell["mean"] == pytest.approx(np.mean(mine))
    reg = s["regret"]["fixed"]["welfare"]
    d = [by[(i, g, "oracle")]["welfare"] - by[(i, g, "fixed")]["welfare"]
         for (i, g, m) in by if m == "fixed"]
    assert reg["mean"] == pytest.approx(np.mean(d))
    v = s["value_of_inference"]["welfare"]
    assert v["gap"] == pytest.approx(np.mean(d)) and set(v) >= {"share", "ci95", "gap_ci95"}
    assert set(s["by_group"]) == {"courteous-opponent", "drawn"}
    assert "paper_order" in s["by_group"]["courteous-opponent"]
    assert (out / "gaps.png").stat().st_size > 5_000
    assert "# Value of inference" in (out / "report.md").read_text()


def test_against_the_recorded_human(capsys):
    """`--opponent-driver log`: the opponent follows its recording step for step (the
    loop's states are the recorded ones), the ego still infers from its actions, and the
    human the ego replaced is reported from the recording."""
    from phmcts.wiring import planning, sources
    from planner.loop.closed_loop import SimConfig, simulate
    assert main(["simulate", "--synthetic", "--opponent-driver", "log", "--gamma-ego", "0.5",
                 "--duration", "2", "--iterations", "2000", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["opponent_driver"] == "log" and doc["gamma_opponent"] is None
    assert doc["opponent_realised_reward"] is None and doc["replaced"]["egoism"] > 0
    assert len({g for _, g in doc["gamma_estimate"]}) > 1  # it infers the human's gamma
    fd = sources.synthetic_file(0, contested=True)
    scene = sources.scene_of(fd, 0)
    ego, opp = planning.agents(scene, 0.5, 0.5)
    cfg = planning.planner_config((scene.ego, scene.opponent))
    replay = planning.replay_of(scene)
    res = simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), cfg,
                   SimConfig(duration_s=2, iterations=1000, opponent_driver="log",
                             belief="fixed"), None, 0, replay=replay)
    n = len(res.t)
    np.testing.assert_allclose(res.s[:, 1], replay.s[:n])
    np.testing.assert_allclose(res.v[:, 1], replay.v[:n])
    with pytest.raises(ValueError, match="no oracle"):
        SimConfig(opponent_driver="log", belief="oracle")
    with pytest.raises(ValueError, match="needs one"):
        simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), cfg,
                 SimConfig(duration_s=1, opponent_driver="log"), None, 0)


@pytest.mark.parametrize("extra, says", [
    (["--opponent-driver", "log", "--setting", "courteous-ego"], "has no gamma"),
    (["--opponent-driver", "log", "--gamma-ego", "0.5", "--belief", "oracle"],
     "takes --belief infer or fixed"),
    (["--opponent-driver", "log", "--gamma-ego", "0.5", "--heuristic", "noisy-gt"],
     "--heuristic learned or none"),
])
def test_log_driver_flags_that_mean_nothing_exit_2(extra, says, capsys):
    assert main(["simulate", "--synthetic", *extra]) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1


def test_a_pair_swapped_is_the_other_role():
    from phmcts.wiring import sources
    pair = sources.scene_of(sources.synthetic_file(0), 0).pair
    sw = pair.swapped()
    assert (sw.ego_id, sw.opponent_id) == (pair.opponent_id, pair.ego_id)
    assert sw.leader != pair.leader and sw.swapped() == pair
    assert sw.ego_distance_m == pair.opponent_distance_m


def test_inference_value_against_recorded_humans(synthetic_dataset, tmp_path, capsys):
    out = tmp_path / "ivlog"
    base = ["experiment", "inference-value", "--data-root", str(synthetic_dataset),
            "--scenario", "SYN_Roundabout", "--split", "all", "--quick", "--max-gap", "1.0",
            "--opponent-driver", "log", "--held-gammas", "0,1"]
    assert main([*base, "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    st, s = doc["settings"], doc["summary"]
    assert st["modes"] == ["infer", "fixed", "fixed@0", "fixed@1"]
    assert st["roles"] == ["leader", "follower"]
    assert len(doc["records"]) == st["n_pairs"] * 2 * 4
    assert {r["group"] for r in doc["records"]} == {"log-leader", "log-follower"}
    for r in doc["records"]:
        assert r["gamma_opponent"] is None and r["replaced"]["egoism"] > 0
        if r["mode"].startswith("fixed@"):
            assert r["final_estimate"] == float(r["mode"].split("@")[1])
    assert s["best_fixed"]["mode"] in st["modes"][1:]
    assert set(s["replaced"]) >= {"time_to_clear_s", "max_abs_jerk"}
    assert "value_of_inference" not in s and "Against the recorded humans" in (
        out / "report.md").read_text()
    assert main([*base, "--modes", "infer,oracle", "--out", str(tmp_path / "x")]) == 2
    assert "no oracle" in capsys.readouterr().err


@pytest.mark.parametrize("extra, says", [
    (["--gamma-pairs", "0/1,0/1"], "bad --gamma-pairs"),
    (["--gamma-pairs", "0/nan"], "bad --gamma-pairs"),
    (["--gamma-pairs", "2/0"], "bad --gamma-pairs"),
    (["--modes", "infer,infer"], "bad --modes"),
    (["--held-gammas", "0,x"], "bad --held-gammas"),
    (["--roles", "both"], "bad --roles"),
    (["--opponent-driver", "log", "--heuristic", "noisy-gt"], "needs --heuristic learned"),
])
def test_inference_value_bad_input(extra, says, synthetic_dataset, tmp_path, capsys):
    assert main(["experiment", "inference-value", "--data-root", str(synthetic_dataset),
                 "--scenario", "SYN_Roundabout", "--split", "all", "--quick", "--max-gap",
                 "1.0", *extra, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0] and not (tmp_path / "o").exists()


def test_gamma_pairs_join_the_presets(synthetic_dataset, tmp_path):
    out = tmp_path / "grid"
    assert main(["experiment", "inference-value", "--data-root", str(synthetic_dataset),
                 "--scenario", "SYN_Roundabout", "--split", "all", "--quick", "--max-gap",
                 "1.0", "--presets", "both-egoistic", "--draws", "0", "--modes",
                 "oracle,fixed", "--gamma-pairs", "0/1,1/0", "--heuristic", "noisy-gt",
                 "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    grid = {(r["gamma_ego"], r["gamma_opponent"]) for r in doc["records"] if r["group"] == "grid"}
    assert grid == {(0.0, 1.0), (1.0, 0.0)} and doc["settings"]["gamma_pairs"] == [[0, 1], [1, 0]]
    assert set(doc["summary"]["by_group"]) == {"both-egoistic", "grid"}
    assert "value_of_inference" not in doc["summary"]  # no infer, no share


def test_a_replayed_humans_rolling_stop_is_not_the_egos_violation():
    """Against recorded humans the loop counted the human's rolling stops at MA's all-way
    stop as stop lines passed without stopping; only planned cars' count now."""
    from planner.loop.sim_record import Outcome
    out = Outcome([(4.5, 1.8), (4.5, 1.8)], (50.0, 50.0), (100.0, 100.0), 10, [20.0, 20.0])
    out.judged[1] = False
    out.observe(0, np.array([[10.0, 5.0], [10.0, 5.0]]), [(0, 0, 0), (0, 50, 0)])
    out.observe(1, np.array([[25.0, 5.0], [25.0, 5.0]]), [(0, 0, 0), (0, 50, 0)])
    assert out.stop_violations == 1  # the ego's, not the human's
