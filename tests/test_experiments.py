"""`phmcts experiment search --quick` end to end, report vs results.json, shard + merge."""

import json
import re

import numpy as np
import pytest

from phmcts.commands.cli import main


def _search(root, out, *extra):
    budget = () if "--quick" in extra else ("--iterations", "100,400")  # (quick sets them)
    return main(["experiment", "search", "--data-root", str(root), "--scenario",
                 "SYN_Roundabout", "--pairs", "1", "--seeds", "2", "--methods",
                 "ph-mcts/noisy-gt,mcts,ibr", *budget, "--out", str(out), *extra])


def test_search_quick_report_matches_results(synthetic_dataset, tmp_path):
    out = tmp_path / "whole"
    assert _search(synthetic_dataset, out, "--quick") == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["experiment"] == "search" and doc["settings"]["iterations"] == [100, 1000, 3000]
    assert len(doc["records"]) == 1 * 2 * 3 * 3
    for r in doc["records"]:  # every plan valued against the follower's best response
        assert len(r["opponent_best_response_actions"]) == 5
        assert r["opponent_best_response_value"] >= 0 and r["ego_value_vs_best_response"] >= 0
        assert r["interaction_gain"] is None or r["interaction_gain"] >= 0
    assert (out / "rewards.png").stat().st_size > 10_000
    report = (out / "report.md").read_text()
    assert "Command: `phmcts experiment search" in report
    s = doc["summary"]
    assert f"{s['coupled_pairs']} of {len(s['interaction_gain_by_pair'])}" in report
    old_score = report.split("the old score")[1]
    for m, curve in doc["summary"]["reward_vs_iterations"].items():
        row = next(line for line in old_score.splitlines() if line.startswith(f"| {m} | "))
        means = [float(x) for x in re.findall(r"(\d+\.\d+) ±", row)]
        assert means == [round(curve[str(n)]["mean"], 3) for n in (100, 1000, 3000)]
    value = report.split("Ego value against the opponent's best response")[1]
    for m, curve in doc["summary"]["value_vs_iterations"].items():
        row = next(line for line in value.splitlines() if line.startswith(f"| {m} | "))
        means = [float(x) for x in re.findall(r"(\d+\.\d+) ±", row)]
        assert means == [round(curve[str(n)]["mean"], 3) for n in (100, 1000, 3000)]
    paired = doc["summary"]["paired_differences"]
    assert set(paired) == {"ph-mcts/noisy-gt - mcts", "ph-mcts/noisy-gt - ibr",
                           "mcts - ibr"}  # no learned runs here
    d = paired["mcts - ibr"]["3000"]
    by = {(r["method"], r["pair_index"], r["seed"]): r["ego_value_vs_best_response"]
          for r in doc["records"] if r["iterations"] == 3000}
    diffs = [by[("mcts", p, s)] - by[("ibr", p, s)] for (m, p, s) in by if m == "mcts"]
    assert d["n"] == 2 and d["mean"] == pytest.approx(np.mean(diffs))  # same pair, seed
    row = next(line for line in report.split("Paired differences")[1].splitlines()
               if line.startswith("| mcts - ibr | "))
    assert f"{d['mean']:.3f} ±" in row
    conv = doc["summary"]["iterations_to_99"]["mcts"]
    hits = []
    for seed in range(2):  # one pair, two seeds: the first budget within 1% of 3000's value
        v = {r["iterations"]: r["ego_value_vs_best_response"] for r in doc["records"]
             if r["method"] == "mcts" and r["seed"] == seed}
        hits.append(min(n for n in v if v[n] >= 0.99 * v[3000]))
    assert conv["n"] == 2 and conv["median"] == np.median(hits)
    assert conv["by_budget"] == {str(n): np.mean([h <= n for h in hits]) for n in (100, 1000, 3000)}
    row = _row(report.split("Runs within 1%")[1], "mcts")
    assert row[1] == f"{conv['median']:.0f}"
    _check_claims(doc, report, hits)


def _check_claims(doc, report, mcts_hits):
    """The claims, the V_Max ratio and the split by game, against the records."""
    s, recs = doc["summary"], doc["records"]
    top = [r for r in recs if r["iterations"] == 3000]
    by = {(r["method"], r["pair_index"], r["seed"]): r for r in top}
    claim = {(c["claim"], c["a"], c["b"]): c for c in s["claims"]}
    above = claim[("above IBR", "mcts", "ibr")]  # one pair: its seeds' mean
    assert above["mean"] == pytest.approx(s["paired_differences"]["mcts - ibr"]["3000"]["mean"])
    assert above["n"] == 1 and above["runs"] == 2 and above["ci95"] == 0
    deeper = claim[("deeper search", "ph-mcts/noisy-gt", "mcts")]
    depth = [by[("ph-mcts/noisy-gt", p, q)]["max_depth"] - by[("mcts", p, q)]["max_depth"]
             for (m, p, q) in by if m == "mcts"]
    assert deeper["runs"] == 2 and deeper["mean"] == pytest.approx(np.mean(depth))
    assert deeper["verdict"] == "not shown"  # one pair: no interval, no verdict
    guided_hits = []
    for seed in range(2):
        v = {r["iterations"]: r["ego_value_vs_best_response"] for r in recs
             if r["method"] == "ph-mcts/noisy-gt" and r["seed"] == seed}
        guided_hits.append(min(n for n in v if v[n] >= 0.99 * v[3000]))
    faster = claim[("faster convergence", "ph-mcts/noisy-gt", "mcts")]
    assert faster["mean"] == pytest.approx(np.mean(np.log10(mcts_hits) - np.log10(guided_hits)))
    assert f"| deeper search | ph-mcts/noisy-gt - mcts | {deeper['mean']:+.3f} ±" in report
    ratio = s["v_max_ratio"]["ph-mcts/noisy-gt / mcts"][0]
    v1 = [np.mean([r["visits_by_layer"][0][0] for r in top if r["method"] == m])
          for m in ("ph-mcts/noisy-gt", "mcts")]
    assert ratio["ratio"] == pytest.approx(v1[0] / v1[1]) and ratio["lo"] <= ratio["hi"]
    game, rest = s["by_game"]["game"], s["by_game"]["no game"]
    assert game["pairs"] == s["coupled_pairs"] and game["pairs"] + rest["pairs"] == 1
    part = game if game["pairs"] else rest
    assert part["value_vs_iterations"]["mcts"]["3000"] == s["value_vs_iterations"]["mcts"]["3000"]
    ibr = s["at_max_iterations"]["ibr"]
    assert ibr["converged_share"] in (0.0, 0.5, 1.0) and ibr["iterations_used"]["mean"] <= 3000


def test_sharded_and_merged_equals_whole(synthetic_dataset, tmp_path):
    assert _search(synthetic_dataset, tmp_path / "whole") == 0
    assert _search(synthetic_dataset, tmp_path / "s1", "--shard", "1/2") == 0
    assert _search(synthetic_dataset, tmp_path / "s2", "--shard", "2/2", "--workers", "2") == 0
    assert main(["experiment", "merge", str(tmp_path / "s1"), str(tmp_path / "s2"), "--out",
                 str(tmp_path / "merged")]) == 0
    whole = (tmp_path / "whole" / "results.json").read_text()
    merged = (tmp_path / "merged" / "results.json").read_text()
    assert whole == merged


def test_bad_experiment_input(synthetic_dataset, tmp_path, capsys):
    assert _search(synthetic_dataset, tmp_path / "x", "--shard", "3/2") == 2
    assert main(["experiment", "merge", str(tmp_path / "nothing"), "--out",
                 str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert "bad --shard" in err and "no results.json" in err and "Traceback" not in err


def _run(kind, root, out, *extra):
    return main(["experiment", kind, "--data-root", str(root), "--scenario", "SYN_Roundabout",
                 "--split", "all", "--out", str(out), *extra])


def _results(kind, root, out, *extra) -> dict:
    assert _run(kind, root, out, *extra) == 0
    return json.loads((out / "results.json").read_text())


def _row(report: str, first_cell: str) -> list[str]:
    line = next(x for x in report.splitlines() if x.startswith(f"| {first_cell}"))
    return [c.strip() for c in line.strip("|").split("|")]


def _mean(cell: str) -> float:
    return float(cell.split("±")[0])


def test_closed_loop_quick_report_matches_results(synthetic_dataset, tmp_path):
    out = tmp_path / "cl"
    assert _run("closed-loop", synthetic_dataset, out, "--quick", "--max-gap", "1.0") == 0
    doc = json.loads((out / "results.json").read_text())
    st = doc["settings"]
    assert doc["experiment"] == "closed-loop" and st["n_pairs"] == 2 and st["duration_s"] == 3.0
    assert len(doc["records"]) == 2 * 3 and st["n_jobs"] == 6
    for r in doc["records"]:
        assert r["first_through"] in ("ego", "opponent", "none")
        assert abs(r["free_gap_s"]) <= 1.0 + 1e-6 and len(r["gamma_error"]) == 7
        assert r["recorded_first"] == "ego"  # the synthetic entering car yields
        assert r["stop_violations"] == 0
        assert "wall_time_s" not in r
    report = (out / "report.md").read_text()
    for name, p in doc["summary"]["by_preset"].items():
        cells = _row(report, name)
        assert int(cells[1]) == p["runs"] == 2
        assert _mean(cells[2]) == round(p["collision_rate"]["mean"], 2)
        assert int(cells[3]) == p["stop_violations"] == 0  # the roundabout has no stops
        most = max(r["max_lateral_accel_mps2"] for r in doc["records"] if r["preset"] == name)
        assert float(cells[4]) == round(p["max_lateral_accel_mps2"], 2) == round(most, 2)
        assert 0 < most <= 4.0 * 1.01  # the game's turns' limit, in the loop
        assert _mean(cells[5]) == round(p["as_expected"]["mean"], 2)
        assert cells[6] == " / ".join(str(p["first"][w]) for w in ("ego", "opponent", "none"))
        assert _mean(cells[8]) == round(p["as_recorded"]["mean"], 2)
        assert _mean(cells[9]) == round(p["min_distance_m"]["mean"], 2)
        errs = _row(report.split("## Gamma-estimate")[1], name)[1:]
        assert [_mean(c) for c in errs] == [round(c["mean"], 2) for c in p["gamma_error"]]
    pairs = report.split("## Pair by pair")[1].split("## Gamma-estimate")[0]
    for p in doc["summary"]["by_pair"]:
        cells = _row(pairs, str(p["pair_index"]))
        assert cells[1] == f"{p['file']:03d}" and cells[-1] == ("yes" if p["meets"] else "no")
        assert cells[2:5] == [f"{p['presets'][n]['as_expected']}/1" for n in
                              ("courteous-ego", "courteous-opponent", "both-egoistic")]
    assert f"{doc['summary']['pairs_meeting']} of 2 pairs" in pairs
    for png in ("gamma_error.png", "first_through.png"):
        assert (out / png).stat().st_size > 10_000


def test_pair_by_pair_acceptance_by_hand():
    from phmcts.experiments.closed_loop import EXPECTED, by_pair

    def rec(i, preset, first, conv, collision=False):
        return {"pair_index": i, "preset": preset, "first_through": first,
                "expected_first": EXPECTED[preset], "converged_at_s": conv,
                "collision": collision}
    good = [rec(0, "courteous-ego", "opponent", None), rec(0, "courteous-opponent", "ego", 1.0),
            rec(0, "both-egoistic", "ego", 1.5)]
    late = [rec(1, "courteous-ego", "opponent", 0.5), rec(1, "courteous-opponent", "ego", 1.6),
            rec(1, "both-egoistic", "ego", 0.2)]
    crash = [rec(2, "courteous-ego", "opponent", None, True),
             rec(2, "courteous-opponent", "ego", 0.1), rec(2, "both-egoistic", "ego", 0.1)]
    order = [rec(3, "courteous-ego", "ego", 0.1), rec(3, "courteous-opponent", "ego", 0.1),
             rec(3, "both-egoistic", "ego", 0.1)]
    got = by_pair(good + late + crash + order, list(EXPECTED), [7, 7, 8, 9])
    assert [p["meets"] for p in got] == [True, False, False, False]
    assert [p["paper_order"] for p in got] == [True, True, True, False]
    assert got[1]["presets"]["courteous-opponent"] == {"runs": 1, "collisions": 0,
                                                      "as_expected": 1, "converged_by": 0}


def test_closed_loop_keeps_only_contested_pairs(synthetic_dataset, tmp_path, capsys):
    # one pair per synthetic file, each with a contested start within 3 s of its frame
    assert _run("closed-loop", synthetic_dataset, tmp_path / "x", "--pairs", "5",
                "--max-gap", "0.3") == 2  # refused before any loop runs
    assert "only 4 contested pairs (free-drive gap <= 0.3 s)" in capsys.readouterr().err


def test_joint_quick_report_matches_results_and_merges(synthetic_dataset, tmp_path):
    args = ("--quick",)  # 4 pairs (all four files), 2 seeds, 3,000 iterations
    assert _run("joint", synthetic_dataset, tmp_path / "whole", *args) == 0
    assert _run("joint", synthetic_dataset, tmp_path / "s1", *args, "--shard", "1/3") == 0
    assert _run("joint", synthetic_dataset, tmp_path / "s2", *args, "--shard", "2/3") == 0
    assert _run("joint", synthetic_dataset, tmp_path / "s3", *args, "--shard", "3/3") == 0
    assert main(["experiment", "merge", *(str(tmp_path / f"s{i}") for i in (1, 2, 3)),
                 "--out", str(tmp_path / "merged")]) == 0
    whole = (tmp_path / "whole" / "results.json").read_text()
    assert whole == (tmp_path / "merged" / "results.json").read_text()
    doc = json.loads(whole)
    report = (tmp_path / "whole" / "report.md").read_text()
    for h, s in doc["summary"]["by_heuristic"].items():
        rows = [r for r in doc["records"] if r["heuristic"] == h]
        assert s["rows"] == len(rows) == 8
        ade = sum(sum(r["inferred_by_step"]) / 5 for r in rows) / len(rows)
        assert abs(s["inferred"]["ADE"]["mean"] - ade) < 1e-9
        cells = _row(report, h)
        assert _mean(cells[2]) == round(s["inferred"]["ADE"]["mean"], 3)
        assert _mean(cells[4]) == round(s["prediction"]["ADE"]["mean"], 3)


def test_heuristics_quick_report_matches_results(synthetic_dataset, tmp_path):
    out = tmp_path / "h"
    doc = _results("heuristics", synthetic_dataset, out, "--quick", "--pairs", "2",
                   "--seeds", "1")
    s = doc["summary"]
    assert doc["settings"]["methods"] == ["learned", "noisy-gt@0.2", "noisy-gt@0.4",
                                          "noisy-gt@0.8"]
    report = (out / "report.md").read_text()
    for v, curve in s["reward_vs_iterations"].items():
        cells = _row(report, v)
        assert [_mean(c) for c in cells[1:]] == [round(curve[str(n)]["mean"], 3)
                                                 for n in (100, 1000, 3000)]
    joint = report.split("Joint prediction")[1]
    for v, e in s["joint_at_max_iterations"].items():
        assert _mean(_row(joint, v)[4]) == round(e["prediction"]["ADE"]["mean"], 3)
    # the noisy-GT draws share their random numbers: the prediction error scales with noise
    pe = [s["joint_at_max_iterations"][f"noisy-gt@{n}"]["prediction"]["ADE"]["mean"]
          for n in ("0.2", "0.4", "0.8")]
    assert pe[0] < pe[1] < pe[2]


def test_bad_new_experiment_input(synthetic_dataset, tmp_path, capsys):
    assert _run("heuristics", synthetic_dataset, tmp_path / "a", "--variants", "noisy") == 2
    assert _run("closed-loop", synthetic_dataset, tmp_path / "b", "--presets", "x") == 2
    assert _run("joint", synthetic_dataset, tmp_path / "c", "--heuristics", "none") == 2
    err = capsys.readouterr().err
    assert "bad variant" in err and "bad --presets" in err and "bad --heuristics" in err
    assert "Traceback" not in err and not (tmp_path / "a").exists()


def test_closed_loop_sharded_and_merged_equals_whole(synthetic_dataset, tmp_path):
    args = ("--quick", "--max-gap", "1.0", "--presets", "both-egoistic")
    assert _run("closed-loop", synthetic_dataset, tmp_path / "whole", *args) == 0
    for i in (1, 2):
        assert _run("closed-loop", synthetic_dataset, tmp_path / f"s{i}", *args,
                    "--shard", f"{i}/2") == 0
    assert main(["experiment", "merge", str(tmp_path / "s2"), str(tmp_path / "s1"),
                 "--out", str(tmp_path / "merged")]) == 0
    whole = (tmp_path / "whole" / "results.json").read_text()
    assert whole == (tmp_path / "merged" / "results.json").read_text()
    assert json.loads(whole)["records"][0]["joint"]["inferred_ade"] is not None


def test_identifiability_quick_report_matches_results(synthetic_dataset, tmp_path):
    out = tmp_path / "id"
    doc = _results("identifiability", synthetic_dataset, out, "--quick", "--max-gap", "1.0",
                   "--gammas", "0.5")
    st = doc["settings"]
    assert st["until_s"] == 0.3 and st["draws"] == 3 and len(doc["records"]) == 2
    for r in doc["records"]:
        truth = r["gamma_opponent"]
        assert r["gammas"] == sorted({0.5, truth}) and r["steps"] == 3 and r["sim_dt"] == 0.1
        counts = np.array(r["counts"])
        assert counts.shape == (3, 2, 6) and np.all(counts.sum(2) == 3)
        i = r["gammas"].index(truth)
        assert r["expected_nats"][i] == 0 and r["realised_nats"][i] == 0
        assert all(x >= 0 for x in r["expected_nats"])
    report = (out / "report.md").read_text()
    for name, p in doc["summary"]["by_preset"].items():
        cells = _row(report, f"{name} ({p['truth']})")
        v = p["against"]["0.5"]
        assert cells[1] == "0.5" and cells[2].startswith(f"{v['expected_median']:.2f} [")
        assert cells[4] == f"{v['sure']}/1"
    for name, p in doc["summary"]["by_preset"].items():
        assert f"- {name} ({p['truth']}): {p['ideal_held_by_1_5_s']}/1 " in report
        assert f"linearly between these: {p['ideal_held_by_1_5_s_interpolated']}/1" in report
        assert len(p["ideal_held_from_s"]) == 1
    assert (out / "information.png").stat().st_size > 10_000
    assert _run("identifiability", synthetic_dataset, tmp_path / "b", "--gammas", "2") == 2


def test_information_by_hand():
    from phmcts.experiments.identifiability import information
    counts = np.zeros((2, 2, 3))
    counts[:, 0, 0] = 9  # the truth always takes action 0
    counts[:, 1, 1] = 9  # the other gamma always action 1
    kl, llr = information(counts, 0, np.array([0, 0]))
    p_t = np.array([9.5, 0.5, 0.5]) / 10.5
    p_o = np.array([0.5, 9.5, 0.5]) / 10.5
    assert kl[0] == 0 and kl[1] == pytest.approx(2 * np.sum(p_t * np.log(p_t / p_o)))
    assert llr[1] == pytest.approx(2 * np.log(9.5 / 0.5))
    same, _ = information(np.ones((4, 2, 3)), 0, np.zeros(4, int))
    np.testing.assert_allclose(same, 0)  # laws alike: nothing to learn


def test_ideal_belief_by_hand():
    """Two gammas, laws [9.5, .5, .5]/10.5 and [.5, 9.5, .5]/10.5: each observed action 0
    multiplies the odds for the first by 19; the belief starts at the prior mean."""
    from phmcts.experiments.identifiability import held_from, ideal_belief
    counts = np.zeros((3, 2, 3))
    counts[:, 0, 0] = counts[:, 1, 1] = 9
    b = ideal_belief(counts, [0.2, 0.8], np.array([0, 1, 1]))
    odds = np.array([1.0, 19.0, 1.0, 1 / 19])  # for 0.2 against 0.8 after 0..3 steps
    np.testing.assert_allclose(b, (0.2 * odds + 0.8) / (odds + 1))
    assert held_from(b[:2], 0.2, 0.1) == pytest.approx(0.1)  # from the first update on
    assert held_from(b, 0.2, 0.1) is None  # the later actions pull it away
    flat = ideal_belief(np.ones((2, 3, 4)), [0.0, 0.5, 1.0], np.zeros(2, int))
    np.testing.assert_allclose(flat, 0.5)  # laws alike: the prior mean throughout
    fine = ideal_belief(counts, [0.2, 0.8], np.array([0, 0, 0]), grid=[0.2, 0.5, 0.8])
    law = np.array([9.5, 0.5, 0.5]) / 10.5, np.array([0.5, 9.5, 0.5]) / 10.5
    mid = (law[0] + law[1]) / 2  # 0.5's law: halfway between the measured ones
    w = np.array([law[0][0], mid[0], law[1][0]]) ** 3
    assert fine[-1] == pytest.approx(w @ [0.2, 0.5, 0.8] / w.sum())


def test_search_from_contested_starts(synthetic_dataset, tmp_path):
    from argparse import Namespace

    from phmcts.wiring.loops import contested_pairs
    doc = _results("search", synthetic_dataset, tmp_path / "c", "--split", "all", "--quick",
                   "--starts", "contested", "--max-gap", "1.0", "--methods", "mcts",
                   "--gamma-ego", "1.0", "--gamma-opponent", "0.8")
    assert doc["settings"]["starts"] == "contested" and doc["records"]
    same = contested_pairs(Namespace(data_root=str(synthetic_dataset), scenario="SYN_Roundabout",
                                     split="all", pairs=4, max_gap=1.0))
    assert doc["settings"]["pairs"] == [{k: p[k] for k in ("file", "ego_id", "opponent_id",
                                                           "frame")} for p in same]


def test_claims_average_each_pairs_seeds_before_the_interval():
    """Three pairs x two seeds with known differences: the claim's interval is over the
    three pair means (the seeds of a pair are not independent), and so is the verdict."""
    from phmcts.experiments.common import mean_ci
    from phmcts.experiments.search_stats import claims
    diff = {(0, 0): 0.10, (0, 1): 0.30, (1, 0): 0.25, (1, 1): 0.15, (2, 0): 0.20,
            (2, 1): 0.22}
    records = []
    for (p, s), d in diff.items():
        for m, v, depth in (("mcts", 1.0, 5), ("ph-mcts/learned", 1.0 + d, 5 + p)):
            records.append({"method": m, "iterations": 10, "pair_index": p, "seed": s,
                            "ego_value_vs_best_response": v, "max_depth": depth})
    out = {c["claim"]: c for c in claims(records, ["ph-mcts/learned", "mcts"], [10])}
    want = mean_ci([0.2, 0.2, 0.21])
    value = out["higher value"]
    assert value["n"] == 3 and value["runs"] == 6
    assert value["mean"] == pytest.approx(want["mean"])
    assert value["ci95"] == pytest.approx(want["ci95"])
    assert value["verdict"] == "reproduced"  # 0.203 ± 0.011
    depth = out["deeper search"]  # pair means 0, 1, 2: 1 ± 1.96
    assert depth["mean"] == pytest.approx(1.0) and depth["verdict"] == "not shown"


def test_the_edges_found_since_exit_2(synthetic_dataset, tmp_path, capsys):
    """(issue 45) Each once broke its promise: a duplicated method ran every job twice,
    a NaN gamma and unreadable or too-late SBC times ended in a Python error (or ran 100 s
    loops), and a shard with no job of the run died in matplotlib with files left."""
    base = ["--data-root", str(synthetic_dataset), "--scenario", "SYN_Roundabout"]
    cases = [
        (["experiment", "search", *base, "--split", "all", "--methods", "mcts,mcts",
          "--out", str(tmp_path / "a")], "names 'mcts' twice"),
        (["experiment", "search", *base, "--split", "all", "--quick", "--iterations", "100",
          "--out", str(tmp_path / "a")], "give --iterations or --quick, not both"),
        (["experiment", "identifiability", *base, "--split", "all", "--gammas", "0,nan",
          "--out", str(tmp_path / "b")], "bad --gammas"),
        (["evaluate-law", *base, "--sbc-at", "a,b"], "bad --sbc-at"),
        (["evaluate-law", *base, "--sbc-at", "100"], "bad --sbc-at"),
        (["experiment", "search", *base, "--split", "all", "--pairs", "1", "--seeds", "1",
          "--methods", "mcts", "--iterations", "100", "--shard", "2/3",
          "--out", str(tmp_path / "c")], "holds no job: this run has 1 job"),
    ]
    for argv, says in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
    assert not any((tmp_path / x).exists() for x in "abc")


def test_the_pool_never_outnumbers_the_jobs_or_cores(monkeypatch):
    """(issue 45) ``--workers 100000`` started every worker up front; now one job runs in
    this process and two jobs in at most two."""
    import os

    from phmcts.experiments import common
    pids = common.run_jobs(lambda job: {"pid": os.getpid()}, [{}], 100_000, "t")
    assert pids == [{"pid": os.getpid()}]
    made = []

    class Pool:
        def __init__(self, n):
            made.append(n)
            raise RuntimeError("stop")
    monkeypatch.setattr(common, "ProcessPoolExecutor", Pool)
    with pytest.raises(RuntimeError):
        common.run_jobs(dict, [{}, {}], 100_000, "t")
    assert made == [min(2, os.cpu_count() or 1)]
