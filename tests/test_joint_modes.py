"""Joint prediction of two drivers: the joint metrics by hand, the product of marginals,
and the game's law over the mode pairs (issue 28)."""

import numpy as np
import pytest

from data.joint_metrics import JointPrediction, boxes_overlap, joint_nll, joint_scores
from data.prediction import Prediction
from planner.game.config import PlannerConfig
from planner.joint.modes import Present, cover, game_joint, mode_egoism


def _pred(modes, probs, agent=0, sigma=0.5):
    modes = np.asarray(modes, float)
    covs = np.broadcast_to(np.eye(2) * sigma ** 2, (*modes.shape[:2], 2, 2)).copy()
    return Prediction(modes, probs, covs, 0.1, 0.0, agent)


def _line(x0, y0, vx, vy, steps=30, dt=0.1):
    t = dt * np.arange(1, steps + 1)[:, None]
    return np.array([x0, y0]) + t * np.array([vx, vy])


def test_the_product_of_marginals_and_its_most_probable_modes():
    a = _pred([_line(0, 0, 5, 0), _line(0, 0, 3, 0)], [0.7, 0.3])
    b = _pred([_line(0, 10, 0, -5), _line(0, 10, 0, -2), _line(0, 10, 0, 0)],
              [0.5, 0.3, 0.2], 1)
    jp = JointPrediction.from_marginals([a, b])
    assert jp.modes.shape == (6, 2, 30, 2)
    np.testing.assert_allclose(jp.probs, [0.35, 0.21, 0.14, 0.15, 0.09, 0.06])
    np.testing.assert_array_equal(jp.modes[4, 0], a.modes[1])  # agent 0's index slowest
    np.testing.assert_array_equal(jp.modes[4, 1], b.modes[1])
    top = jp.top(3)
    np.testing.assert_allclose(top.probs, np.array([0.35, 0.21, 0.15]) / 0.71)


def test_joint_metrics_by_hand():
    gt = np.stack([_line(0, 0, 5, 0), _line(0, 10, 0, -2)])  # [2, 30, 2]
    off = gt.copy()
    off[0] += [0.0, 3.0]  # agent 0 three metres to the side, agent 1 exact
    modes = np.stack([off, gt + [10.0, 0.0]])  # [2 modes, 2 agents, 30, 2]
    covs = np.broadcast_to(np.eye(2), (2, 2, 30, 2, 2)).copy()
    jp = JointPrediction(modes, [0.6, 0.4], covs, 0.1, 0.0)
    s = joint_scores(jp, gt, np.array([0.0, -np.pi / 2]), np.array([5.0, 2.0]),
                     np.array([[0.0, 0.0], [0.0, 10.0]]), np.array([0.0, -np.pi / 2]),
                     [(4.0, 2.0), (4.0, 2.0)], k=2)
    assert s["minJointADE2"] == pytest.approx(1.5) and s["minJointFDE2"] == pytest.approx(1.5)
    assert s["jointMR2"] == 1.0  # 3 m lateral: no joint mode has both within 1 m
    assert s["overlap_rate"] == 0.0
    # the NLL by hand: identity covariances, 60 points per mode
    m2 = [((off - gt) ** 2).sum(), ((modes[1] - gt) ** 2).sum()]
    log_mode = np.log([0.6, 0.4]) - 0.5 * np.array(m2) - 60 * np.log(2 * np.pi)
    want = -np.log(np.exp(log_mode).sum()) / 60
    assert joint_nll(jp, gt) == pytest.approx(want)
    hit = JointPrediction(np.stack([gt]), [1.0], covs[:1], 0.1, 0.0)
    assert joint_scores(hit, gt, np.array([0.0, -np.pi / 2]), np.array([5.0, 2.0]),
                        gt[:, 0], np.array([0.0, -np.pi / 2]), [(4.0, 2.0)] * 2, 1)[
        "jointMR1"] == 0.0


def test_boxes_overlap_like_the_planners_test():
    from planner.game.safety import boxes_overlap as planner_overlap
    rng = np.random.default_rng(0)
    for _ in range(300):
        x1, y1, x2, y2 = rng.uniform(-4, 4, 4)
        h1, h2 = rng.uniform(-np.pi, np.pi, 2)
        got = boxes_overlap(np.array([x1, y1]), h1, (4.0, 1.8), np.array([x2, y2]), h2,
                            (5.0, 2.0))
        assert bool(got) == planner_overlap((x1, y1, h1, 2.0, 0.9), (x2, y2, h2, 2.5, 1.0))


def _crossing():
    """A leader along x through the origin and a follower down y through it, each with
    a fast mode (through the crossing at the same time) and a slow one."""
    lead = _pred([_line(-10, 0, 8, 0), _line(-10, 0, 2, 0)], [0.5, 0.5])
    foll = _pred([_line(0, 10, 0, -8), _line(0, 10, 0, -2)], [0.5, 0.5], 1)
    present = np.array([[-10.0, 0.0], [0.0, 10.0]])
    return lead, foll, present, np.array([0.0, -np.pi / 2]), np.array([8.0, 8.0])


def test_the_game_removes_colliding_mode_pairs_and_keeps_the_rest():
    lead, foll, start, h0, v0 = _crossing()
    cfg = PlannerConfig()
    sizes = [(4.0, 1.8), (4.0, 1.8)]
    prior = JointPrediction.from_marginals([lead, foll])
    now = Present(start, h0, v0, sizes)
    flat = game_joint(lead, foll, now, cfg, rationality=0.0)
    np.testing.assert_allclose(flat.probs, prior.probs)  # lambda 0: the marginals' product
    g = game_joint(lead, foll, now, cfg, rationality=30.0)
    assert g.probs.sum() == pytest.approx(1.0)
    assert g.probs[0] < 0.05 * prior.probs[0]  # both fast: they meet at the crossing
    assert g.probs[0] == g.probs.min()
    eg = mode_egoism(lead, start[0], 8.0, cfg)
    assert eg[0] > eg[1] and np.all((eg >= 0) & (eg <= 1))  # holding 8 m/s beats braking


def test_cover_keeps_each_cluster_and_its_mass():
    base = np.stack([_line(0, 0, 5, 0), _line(0, 10, 0, -5)])
    modes = np.stack([base + [0.0, d] for d in (0.0, 0.1, 0.2, 8.0)])
    covs = np.broadcast_to(np.eye(2), (4, 2, 30, 2, 2)).copy()
    jp = JointPrediction(modes, [0.3, 0.3, 0.3, 0.1], covs, 0.1, 0.0)
    two = cover(jp, 2)
    assert two.j == 2 and two.probs.sum() == pytest.approx(1.0)
    assert 3 in [int(np.argmin(np.abs(modes[:, 0, -1, 1] - m[0, -1, 1]))) for m in two.modes]
    np.testing.assert_allclose(sorted(two.probs), [0.1, 0.9])
    assert cover(jp, 6) is jp


def test_the_courtesy_posterior_reads_the_recorded_past():
    from planner.joint.courtesy import GAMMAS, PastWindow, courtesy_posterior
    cfg = PlannerConfig()
    # no conflict (parallel roads far apart): each driver a fast and a slow mode
    lead = _pred([_line(0, 0, 8, 0), _line(0, 0, 2, 0)], [0.5, 0.5])
    foll = _pred([_line(0, 50, 8, 0), _line(0, 50, 2, 0)], [0.5, 0.5], 1)
    start = np.array([[0.0, 0.0], [0.0, 50.0]])
    sizes = ((4.0, 1.8), (4.0, 1.8))
    post, est = courtesy_posterior([], cfg)
    np.testing.assert_allclose(post, 1 / len(GAMMAS) ** 2)
    assert est == pytest.approx((0.5, 0.5))
    # the follower was seen taking its fast mode: an egoistic follower explains it best
    seen = np.stack([lead.modes[1, :5], foll.modes[0, :5]])
    w = PastWindow((lead, foll), Present(start, np.zeros(2), np.array([5.0, 5.0]), sizes),
                   seen)
    post, (g_l, g_f) = courtesy_posterior([w], cfg, rationality=30.0)
    assert post.sum() == pytest.approx(1.0)
    # an observation at most doubles a candidate's odds here (p(fast | gamma 0) = 1/2)
    assert np.all(np.diff(post.sum(0)) > 0) and 0.55 < g_f < 0.6
    assert np.all(np.diff(post.sum(1)) < 0) and g_l < 0.45  # the leader took its slow mode


def test_evaluate_joint_reports_the_joint_metrics(synthetic_dataset, capsys, tmp_path):
    import json

    from phmcts.commands.cli import main
    args = ["evaluate-joint", "--data-root", str(synthetic_dataset), "--scenario",
            "SYN_Roundabout", "--files", "0", "--pairs", "2", "--heuristic", "noisy-gt",
            "--iterations", "300"]
    assert main(args + ["--plot-pair", "5", "--plot", str(tmp_path / "j.png")]) == 2
    assert "--plot-pair 5" in capsys.readouterr().err and not (tmp_path / "j.png").exists()
    assert main(args + ["--json", "--plot", str(tmp_path / "j.png")]) == 0
    assert (tmp_path / "j.png").stat().st_size > 0
    doc = json.loads(capsys.readouterr().out)
    j = doc["joint"]
    assert j["windows"] >= 1 and len(j["gammas"]) == j["windows"]
    assert 0 < j["game_ms_per_pair"]["median"] <= j["game_ms_per_pair"]["p90"]
    for method in ("marginal", "game", "game_gamma05", "cover_only"):
        for key in ("minJointADE6", "minJointFDE6", "jointMR6", "overlap_rate", "nll"):
            assert j[method][key]["n"] == j["windows"]
            assert np.isfinite(j[method][key]["mean"])
    assert j["game_minus_marginal"]["minJointFDE6"]["n"] == j["windows"]
    assert all(0 <= g <= 1 for pair in j["gammas"] for g in pair)
