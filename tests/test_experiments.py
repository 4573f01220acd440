"""`phmcts experiment search --quick` end to end, report vs results.json, shard + merge."""

import json
import re

from phmcts.cli import main


def _search(root, out, *extra):
    return main(["experiment", "search", "--data-root", str(root), "--scenario",
                 "SYN_Roundabout", "--pairs", "1", "--seeds", "2", "--methods",
                 "ph-mcts/noisy-gt,mcts,ibr", "--iterations", "100,400", "--out", str(out),
                 *extra])


def test_search_quick_report_matches_results(synthetic_dataset, tmp_path):
    out = tmp_path / "whole"
    assert _search(synthetic_dataset, out, "--quick") == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["experiment"] == "search" and doc["settings"]["iterations"] == [100, 1000, 3000]
    assert len(doc["records"]) == 1 * 2 * 3 * 3
    assert (out / "rewards.png").stat().st_size > 10_000
    report = (out / "report.md").read_text()
    assert "Command: `phmcts experiment search" in report
    for m, curve in doc["summary"]["reward_vs_iterations"].items():
        row = next(line for line in report.splitlines() if line.startswith(f"| {m} | "))
        means = [float(x) for x in re.findall(r"(\d+\.\d+) ±", row)]
        assert means == [round(curve[str(n)]["mean"], 3) for n in (100, 1000, 3000)]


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
