"""The learned law of the opponent: features, the law's decision in the inference, the
network's fit and checkpoint, the labelling loop, ``train-law`` and ``evaluate-law``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from data.traffic import Obstacle
from planner.loop.closed_loop import LoopHeuristic, SimConfig, simulate
from planner.game.config import PlannerConfig
from planner.inference.inference import GammaEstimator, InferenceConfig
from planner.inference.law import (FEATURES, N_FEATURES, LawDecision, law_decision,
                                   law_features)
from tests.test_planner import _crossing


def test_features_in_path_coordinates():
    ego, opp = _crossing(v_e=8.0, v_o=5.0, s_e=20.0, s_o=22.0)
    x = law_features(ego, opp, (40.0, 40.0), None)
    assert x.shape == (N_FEATURES,) == (len(FEATURES),) and np.all(np.isfinite(x))
    f = dict(zip((n for n, _ in FEATURES), x))
    assert f["d_ip_opponent"] == pytest.approx(18 / 20) and f["d_ip_ego"] == pytest.approx(1.0)
    assert f["v_opponent"] == pytest.approx(0.5) and f["tta_ego"] == pytest.approx(2.5 / 4)
    assert f["cos_crossing"] == pytest.approx(0.0, abs=1e-6)  # a right-angle crossing
    assert f["has_prediction"] == 0 and f["gap_ahead_opponent"] == 1.0
    # a car stopped 10 m ahead of the opponent on its path
    ob = Obstacle(np.array([[0.0, -8.0]] * 30), np.full(30, np.pi / 2), np.ones(30, bool),
                  4.5, 1.8, 0.1, 0.0, 99)
    f = dict(zip((n for n, _ in FEATURES), law_features(ego, opp, (40, 40), None, [ob], 0.0)))
    assert f["gap_ahead_opponent"] == pytest.approx(10 / 40, abs=0.01)
    assert f["speed_ahead_opponent"] == 0.0 and f["gap_ahead_ego"] == 1.0
    # the stretch of the opponent's path the stopped car blocks: its centre 10 m ahead,
    # less the two bounding radii (about 5.5 m with margins) and a path sample; the
    # ego's path passes 8 m from it, out of reach
    blocked = [f[f"blocked_opponent_{t}"] for t in range(1, 6)]
    assert blocked == pytest.approx([(10 - 5.5) / 40] * 5, abs=0.02)
    assert all(f[f"blocked_ego_{t}"] == 1.0 for t in range(1, 6))


def test_features_of_a_prediction():
    from data.prediction import Prediction
    from planner.game.ranges import ranges_from_prediction
    ego, opp = _crossing(v_e=8.0)
    pts = np.stack([ego.path.xy(20.0 + 8.0 * 0.1 * (k + 1)) for k in range(30)])
    pred = Prediction(pts[None], np.ones(1), np.broadcast_to(np.eye(2) * 0.04, (1, 30, 2, 2)),
                      0.1, 0.0, 0)
    r = ranges_from_prediction(pred, ego, PlannerConfig(), agent=0)
    f = dict(zip((n for n, _ in FEATURES), law_features(ego, opp, (40, 40), r)))
    assert f["has_prediction"] == 1
    assert f["pred_ds_top"] == f["pred_ds_min"] == f["pred_ds_max"] == f["pred_ds_5"]
    for t in range(1, 6):  # constant speed: 4 m a planning step
        assert f[f"pred_ds_{t}"] == pytest.approx(4 * t / 20, abs=0.02)
        assert f[f"pred_v_{t}"] == pytest.approx(0.8, abs=0.02)


def test_law_decision_checks_the_law():
    gammas = np.array([0.0, 0.5, 1.0])
    good = law_decision(lambda x, g, ge: np.full((len(g), 6), 1 / 6), np.zeros(N_FEATURES),
                        gammas, 0.5, 6)
    assert good.pi.shape == (3, 6) and good.lam == 1.0
    for bad in (np.ones((3, 5)) / 5, np.ones((3, 6)), np.full((3, 6), np.nan)):
        with pytest.raises(ValueError):
            law_decision(lambda x, g, ge, b=bad: b, np.zeros(N_FEATURES), gammas, 0.5, 6)


def test_a_law_decision_updates_by_bayes_rule():
    est = GammaEstimator(InferenceConfig(candidates=(0.0, 1.0), law="learned"))
    pi = np.array([[0.7, 0.1, 0.1, 0.05, 0.03, 0.02], [0.1, 0.1, 0.1, 0.1, 0.1, 0.5]])
    acts = PlannerConfig().actions
    # the opponent at 5 m/s took action 0 (-3 m/s^2) over 0.1 s
    w = est.observe(LawDecision(pi), 5.0, 4.7, 0.1, 12.0, acts)
    assert w == 1.0  # kappa 1 (run length 1 for the learned law), lambda 1
    m = est.match(acts, -3.0)
    lik = pi @ m
    np.testing.assert_allclose(est.weights, lik / lik.sum(), rtol=1e-9)
    assert est.estimate < 0.2


def test_law_source_and_its_run_length():
    assert InferenceConfig().law == "search" and InferenceConfig().run_length == 1.5
    assert InferenceConfig(law="learned").run_length == 1.0
    with pytest.raises(ValueError):
        InferenceConfig(law="oracle")


def test_the_loop_with_a_law_and_a_state_hook():
    ego, opp = _crossing(gamma=(1.0, 0.2))
    cfg, seen = PlannerConfig(), []

    def law(x, g, ge):  # egoistic candidates brake less: a law that tells them apart
        p = np.full((len(g), 6), 0.02)
        p[:, 0] += 0.9 * (1 - g)
        p[:, 4] += 0.9 * g
        return p / p.sum(1, keepdims=True)

    sim = SimConfig(duration_s=0.5, iterations=300, inference=InferenceConfig(law="learned"))
    r = simulate(ego, opp, (40.0, 40.0), cfg, sim, LoopHeuristic("none"), 0, law=law,
                 on_state=seen.append)
    assert [s.k for s in seen] == list(range(len(r.t) - 1))
    for s in seen:
        assert s.features.shape == (N_FEATURES,) and 0 <= s.action < 6
        assert s.weights.shape == (11,) and s.opponent.gamma == 0.2
    assert np.all(r.evidence[:-1] == 1.0)
    with pytest.raises(ValueError):
        simulate(ego, opp, (40.0, 40.0), cfg, sim, LoopHeuristic("none"), 0)
    with pytest.raises(ValueError):
        simulate(ego, opp, (40.0, 40.0), cfg, SimConfig(duration_s=0.2, iterations=100),
                 LoopHeuristic("none"), 0, law=law)


def test_soft_cross_entropy_recovers_the_law_over_seeds():
    """Trained on one draw per row of a known law, the net learns the law's
    probabilities, not its argmax."""
    import torch

    from models.law_net import LawNetConfig, law_probs
    from training.law import LawTrainConfig, fit_law
    rng = np.random.default_rng(0)
    n = 6000
    x = rng.normal(size=(n, 3))
    g = np.stack([rng.uniform(size=n), rng.uniform(size=n)], 1)
    logits = np.stack([x[:, 0], 2 * g[:, 0] - 1, np.zeros(n)], 1)
    p = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    draws = np.array([rng.choice(3, p=q) for q in p])
    counts = np.eye(3)[draws]
    cfg = LawNetConfig(n_features=3, n_actions=3, hidden=32, layers=2, floor=0.0)
    fit = fit_law(x, g, counts, np.arange(n) // 20, cfg,
                  LawTrainConfig(members=1, epochs=15, seed=0))
    xs = torch.as_tensor((x - fit.mean) / fit.scale, dtype=torch.float32)
    with torch.no_grad():
        q = law_probs(fit.nets, 0.0, xs, torch.as_tensor(g, dtype=torch.float32)).numpy()
    kl = float(np.mean((p * np.log(p / q)).sum(1)))
    assert kl < 0.02
    assert np.mean(np.abs(q - p)) < 0.06 and q.max(1).mean() < 0.9


def test_law_checkpoint_round_trip_and_bad_files(tmp_path):
    from models.checkpoint import CheckpointError
    from models.law_net import LawNet, LawNetConfig, LearnedLaw, save_law
    cfg = LawNetConfig(n_features=N_FEATURES)
    nets = [LawNet(cfg), LawNet(cfg)]
    path = save_law(tmp_path / "law.pt", cfg, nets, np.zeros(N_FEATURES),
                    np.ones(N_FEATURES), {"states": 3})
    law = LearnedLaw.load(path)
    pi = law(np.zeros(N_FEATURES), np.linspace(0, 1, 11), 0.5)
    assert pi.shape == (11, 6) and np.allclose(pi.sum(1), 1) and pi.min() >= 0.01 / 6
    assert law.meta["states"] == 3 and not list(tmp_path.glob(".*tmp"))
    with pytest.raises(ValueError):
        law(np.zeros(3), np.linspace(0, 1, 11), 0.5)
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    for bad in (tmp_path / "bad.pt", tmp_path / "missing.pt"):
        with pytest.raises(CheckpointError):
            LearnedLaw.load(bad)
    import torch
    torch.save({"format": "phmcts-law", "version": 1, "config": {"n_features": 2},
                "members": [], "mean": torch.zeros(2), "scale": torch.ones(2)},
               tmp_path / "empty.pt")
    with pytest.raises(CheckpointError, match="no trained member"):
        LearnedLaw.load(tmp_path / "empty.pt")


def test_counts_and_the_noise_floor():
    from phmcts.law.labels import counts_of, noise_floor
    rows = {"action": np.array([0, 1, 2, 2]), "twin": np.array([-1, 1, 3, -1])}
    np.testing.assert_array_equal(counts_of(rows, 4), [[1, 0, 0, 0], [0, 2, 0, 0],
                                                       [0, 0, 1, 1], [0, 0, 1, 0]])
    nf = noise_floor(rows)
    assert nf["twins"] == 2 and nf["agreement"] == 0.5
    assert nf["nats_lower_bound"] == pytest.approx(np.log(2), abs=1e-4)


def test_law_scores_by_hand():
    from phmcts.law.scores import law_scores
    ref = np.array([[[0.5, 0.5], [0.9, 0.1]]])  # one state, two gammas
    arr = {"reference": ref, "learned": ref.copy(), "search": np.array([[[1.0, 0.0],
                                                                        [0.5, 0.5]]]),
           "match": np.array([[0.0, 1.0]]), "action": np.array([1])}
    s = law_scores(arr, truth=0)
    assert s["learned"]["kl_sum"] == pytest.approx(0.0, abs=1e-9)
    assert s["learned"]["nats_sum"] == pytest.approx(np.log(2))
    assert s["learned"]["evidence"] == pytest.approx([0.0, np.log(0.5 / 0.1)], abs=1e-4)
    assert s["search"]["nats_sum"] == pytest.approx(-np.log(1e-6), rel=1e-3)
    assert s["search"]["agree"] == 0


def test_calibration_summary():
    from phmcts.law.scores import sbc_summary
    flat = [{"u": [u]} for u in np.linspace(0.01, 0.99, 50)]
    low = [{"u": [u]} for u in np.linspace(0.0, 0.1, 50)]
    assert sbc_summary(flat, [1.5])["1.5"]["ks_p"] > 0.5
    bad = sbc_summary(low, [1.5])["1.5"]
    assert bad["ks_p"] < 1e-6 and bad["histogram"] == [50, 0, 0, 0, 0]


def test_train_and_evaluate_law_quick(synthetic_dataset, tmp_path, capsys):
    from phmcts.commands.cli import main
    root = ["--data-root", str(synthetic_dataset), "--scenario", "SYN_Roundabout",
            "--max-gap", "1.0"]
    out = tmp_path / "law.pt"
    # a dataset's scenario and a layout of the synthetic family, written into OUT.parts
    assert main(["train-law", *root[:-3], "SYN_Roundabout,SYN_Junction_X60", *root[-2:],
                 "--quick", "--workers", "1", "--extra", "1",
                 "--label-every", "1", "--twin-every", "2", "--members", "1",
                 "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    # 2 scenarios x 2 rounds, 1 s loops, 1 extra search a step
    assert doc["states"] == 2 * 2 * 10 and doc["rows"] == 2 * 2 * 10 * 2
    assert doc["searches"] == doc["rows"] + doc["noise_floor"]["twins"]
    assert doc["train_wall_s"] > 0 and doc["threads"]["torch_fit"] == 2
    from models.law_net import load_law
    meta = load_law(out)[4]
    assert meta["states"] == doc["states"] and meta["settings"]["split"] == "train"
    assert meta["settings"]["scenario"] == "SYN_Roundabout,SYN_Junction_X60"
    assert meta["files"] == {"SYN_Roundabout": [0, 1], "SYN_Junction_X60": [0, 1]}
    assert (tmp_path / "law.pt.parts" / "synthetic" / "maps" / "SYN_Junction_X60.osm").exists()
    # a synthetic layout needs no --data-root: its validation files written for the run
    assert main(["evaluate-law", "--scenario", "SYN_Junction_X120", "--quick", "--sbc", "0",
                 "--law", str(out), "--json"]) == 0
    held = json.loads(capsys.readouterr().out)
    assert held["scenario"] == "SYN_Junction_X120" and held["states"] == 2 * 3  # 2 presets, 0.3 s
    assert main(["evaluate-law", *root, "--split", "train", "--quick", "--law", str(out),
                 "--json", "--out", str(tmp_path / "eval")]) == 0
    ev = json.loads(capsys.readouterr().out)
    for name in ("learned", "search", "reference"):
        v = ev["laws"][name]
        assert v["kl_to_reference"] >= 0 and v["nats_per_observation"] > 0
        assert 0 <= v["agreement"] <= 1
    assert ev["laws"]["reference"]["kl_to_reference"] == pytest.approx(0.0, abs=1e-6)
    diff = ev["learned_minus_search"]["nats_per_observation"]
    assert diff["n"] == 2 and diff["ci95"] >= 0  # one pair x two presets, paired
    gap = ev["laws"]["learned"]["nats_per_observation"] - ev["laws"]["search"][
        "nats_per_observation"]
    assert diff["mean"] == pytest.approx(gap, abs=2e-3)  # equal steps a loop: the same mean
    assert ev["checkpoint"]["states"] == doc["states"] and ev["calibration"]["1.5"]["n"] == 2
    assert (tmp_path / "eval" / "calibration.png").stat().st_size > 5_000
    report = (tmp_path / "eval" / "report.md").read_text()
    for name, v in ev["laws"].items():
        assert f"| {name} | {v['kl_to_reference']:.3f} | {v['nats_per_observation']:.3f} |" \
            in report


def test_bad_law_input_is_one_line(synthetic_dataset, tmp_path, capsys):
    from phmcts.commands.cli import main
    base = ["--data-root", str(synthetic_dataset), "--scenario", "SYN_Roundabout"]
    cases = [["train-law", *base, "--out", str(tmp_path / "x.txt")],
             ["train-law", *base, "--label-every", "2", "--twin-every", "3",
              "--out", str(tmp_path / "x.pt")],
             ["evaluate-law", *base, "--law", str(tmp_path / "none.pt")],
             ["simulate", "--synthetic", "--setting", "both-egoistic", "--law",
              "learned", "--searches", "candidates"]]
    for argv in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("phmcts: error:")
    assert not (tmp_path / "x.pt").exists()


@pytest.mark.parametrize("s0,v0,vmax", [(3.0, 4.0, 12.0), (0.0, 11.5, 12.0), (1.0, 0.5, 12.0)])
def test_held_actions_in_closed_form_equal_the_planners_steps(s0, v0, vmax):
    from planner.game.dynamics import advance
    from planner.inference.law import held
    acts, times = np.array([-3.0, -2, -1, 0, 1, 2]), 0.1 * np.arange(1, 26)
    s, v = held(s0, v0, acts, times, vmax)
    for j, a in enumerate(acts):
        sj, vj = s0, v0
        for k in range(len(times)):
            sj, vj = advance(sj, vj, a, 0.1, vmax)
            assert s[j, k] == pytest.approx(sj, abs=1e-9) and v[j, k] == pytest.approx(vj)


def test_probes_see_the_conflict_and_the_reward():
    ego, opp = _crossing(v_e=8.0, v_o=8.0, s_e=20.0, s_o=22.0)  # both 2.5 s from the point
    f = dict(zip((n for n, _ in FEATURES), law_features(ego, opp, (40, 40), None)))
    # braking hardest keeps the opponent farthest from a constant-speed ego; holding
    # its speed meets it nearly at the point
    assert f["gap_0_mean"] == max(f[f"gap_{j}_mean"] for j in range(6))
    assert f["gap_3_mean"] < 0.1 and f["gap_3_mean"] == f["gap_3_min"]  # one mode
    # comfort and progress: holding 0 m/s^2 at 8 m/s beats braking at -3 m/s^2
    assert f["egoism_3"] > f["egoism_0"] and 0 < f["egoism_0"] < 1


def test_train_law_fails_before_it_writes_its_parts(synthetic_dataset, tmp_path, capsys):
    """(issue 45) an unknown scenario, a checkpoint that is no checkpoint and a Ray
    address that is no address: one line, exit 2, no ``OUT.parts/`` left."""
    from phmcts.commands.cli import main
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x80not a pickle")
    out = tmp_path / "law.pt"
    root = ["--data-root", str(synthetic_dataset)]
    for extra in (["--scenario", "NOPE"],
                  ["--scenario", "SYN_Roundabout", "--checkpoint", str(bad), "--quick"],
                  ["--scenario", "SYN_Roundabout", "--backend", "ray", "--address", "garbage"]):
        assert main(["train-law", *root, *extra, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("phmcts: error:")
        assert not (tmp_path / "law.pt.parts").exists()


def test_a_damaged_part_is_labelled_again(tmp_path):
    """(issue 45) a corrupt part under `train-law --resume` failed with a Python error;
    now it is removed and its loop run again, a whole one kept."""
    from phmcts.law.labels import ROW_FIELDS, part_ok, part_path
    job = {"round": 0, "job_index": 3}
    path = part_path(tmp_path, job)
    path.parent.mkdir(parents=True)
    assert not part_ok(tmp_path, job)
    path.write_bytes(b"PK\x03\x04 cut short")
    assert not part_ok(tmp_path, job) and not path.exists()
    np.savez(path, **{k: np.zeros(4) for k in ROW_FIELDS})
    assert part_ok(tmp_path, job)
    np.savez(path, **{k: np.zeros(4) for k in ROW_FIELDS[1:]})  # other arrays
    assert not part_ok(tmp_path, job)
