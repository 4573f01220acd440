"""The multi-agent track's protocol (issue 47): cases cut by the documented rule, the
track's metrics as its README and calculate_collision.py define them, the joint
selections from marginals, the learned joint head and ``evaluate-joint --protocol
multi-agent``."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from data.cases import FUTURE, HISTORY, Case, CaseConfig, cut_cases, most_interactive
from data.joint_select import (Marginals, cover_choices, greedy_cover, pooled_cover,
                               product_top)
from data.multi_agent_metrics import case_scores, circles, cross_collisions
from data.tracks import table_from_frame


def _table(tracks: list[tuple[int, int, int, float]]):
    """Tracks ``(id, first frame, frames, y)`` driving along x at 5 m/s."""
    rows = []
    for tid, first, n, y in tracks:
        for k in range(n):
            rows.append((tid, first + k, (first + k) * 100, "car", 5.0 * 0.1 * k, y, 5.0,
                         0.0, 0.0, 4.5, 1.8))
    return table_from_frame(pd.DataFrame(rows, columns=["track_id", "frame_id",
                                                         "timestamp_ms", "agent_type", "x",
                                                         "y", "vx", "vy", "psi_rad",
                                                         "length", "width"]))


def _case(n: int = 3, gap: float = 3.0) -> Case:
    """``n`` cars side by side ``gap`` m apart, driving along x at 5 m/s."""
    t = np.arange(HISTORY + FUTURE) * 0.5
    xy = np.stack([np.stack([t, np.full_like(t, i * gap)], -1) for i in range(n)])
    return Case(0, HISTORY - 1, tuple(range(1, n + 1)), 0, xy, np.zeros((n, len(t))),
                np.full((n, len(t)), 5.0), np.tile([4.5, 1.8], (n, 1)))


def test_cases_are_the_fully_observed_windows_with_two_scored_agents():
    # track 1 and 2 cover frames 0-79 (two windows); 3 only 0-45 (the first); 4 is too short
    table = _table([(1, 0, 80, 0.0), (2, 0, 80, 20.0), (3, 0, 46, 45.0), (4, 30, 20, 9.0)])
    cases = cut_cases(table, 7)
    assert [c.frame for c in cases] == [HISTORY - 1]  # the second window has 2 agents only
    c = cases[0]
    assert c.track_ids == (1, 2, 3) and c.xy.shape == (3, HISTORY + FUTURE, 2)
    assert c.interesting == 1  # the middle car has the most others within 30 m
    assert c.scored.tolist() == [True, False, True] and c.to_json()["interesting"] == 2
    assert len(cut_cases(table, 7, CaseConfig(min_scored=1))) == 2
    with pytest.raises(ValueError):
        CaseConfig(stride=0)


def test_the_interesting_agent_ties_to_the_lower_track_id():
    assert most_interactive(np.array([[0.0, 0.0], [100.0, 0.0]]), (9, 4)) == 1


def test_the_truth_scores_zero_and_a_shift_scores_its_size():
    c = _case()
    s = case_scores(c.future[None], c)
    assert s["minJointADE"] == s["minJointFDE"] == s["minJointMR"] == 0
    assert s["cross_collision_rate"] == 0
    off = c.future.copy()
    off[:, :, 0] += 1.5  # 1.5 m ahead: beyond the 1.25 m longitudinal threshold at 5 m/s
    s = case_scores(np.stack([off, c.future]), c)
    assert s["minJointFDE"] == 0 and s["minJointMR"] == 0  # the min over the modes
    s = case_scores(off[None], c)
    assert s["minJointFDE"] == pytest.approx(1.5) and s["minJointMR"] == 1.0


def test_circles_follow_calculate_collision():
    xy, yaw = np.zeros(2), np.array(0.0)
    c = circles(xy, yaw, 3.5, 1.8)
    assert np.isnan(c[2:]).all() and np.allclose(c[:2, 0], [-0.85, 0.85])
    assert np.isfinite(circles(xy, yaw, 5.0, 1.8)).sum() == 6
    assert np.allclose(circles(xy, yaw, 9.0, 2.0)[3:, 0], [-1.75, 1.75])


def test_cross_collisions_count_scored_pairs_only():
    c = _case(3, gap=1.0)  # 1 m apart: within (1.8 + 1.8) / sqrt(3.8) = 1.85 m
    yaw = np.zeros((1, 3, FUTURE))
    among = np.array([True, True, True])
    assert cross_collisions(c.future[None], yaw, c.sizes, among).tolist() == [True]
    far = _case(3, gap=5.0)
    assert cross_collisions(far.future[None], yaw, far.sizes, among).tolist() == [False]
    # two colliding only with the (unscored) interesting agent: no cross collision
    close = far.future.copy()
    close[1] = close[0] + [0.0, 1.0]
    assert cross_collisions(close[None], yaw, far.sizes, np.array([False, True, True]))[0] \
        == np.False_
    s = case_scores(np.stack([c.future, far.future]), c)  # the case's first agent unscored
    assert s["cross_collision_rate"] == 0.5 and s["consistent_minJointMR"] <= 1


def test_consistent_mr_is_one_when_every_mode_collides():
    c = _case(3, gap=1.0)
    c = Case(c.file, c.frame, c.track_ids, 0, c.xy, c.psi, c.speed, c.sizes)
    s = case_scores(c.future[None], c)
    assert s["minJointMR"] == 0 and s["consistent_minJointMR"] == 1.0


def _marginals(n: int = 3, k: int = 6, seed: int = 0) -> Marginals:
    rng = np.random.default_rng(seed)
    modes = rng.normal(size=(n, k, FUTURE, 2)).cumsum(2)
    probs = rng.dirichlet(np.ones(k), size=n)
    return Marginals(modes, probs)


def test_product_top_is_the_most_probable_choices_best_first():
    m = _marginals(3, 4)
    top = product_top(m, 6)
    grid = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    logp = np.log(m.probs[np.arange(3), grid]).sum(1)
    best = grid[np.argsort(-logp, kind="stable")[:6]]
    got = np.log(m.probs[np.arange(3), top]).sum(1)
    assert np.allclose(got, np.sort(logp)[::-1][:6]) and (top[0] == best[0]).all()


def test_the_cover_is_greedy_and_reproducible():
    m = _marginals(4)
    a = cover_choices(m, np.ones(4, bool), np.random.default_rng(1))
    b = cover_choices(m, np.ones(4, bool), np.random.default_rng(1))
    assert a.shape == (6, 4) and (a == b).all() and len({tuple(r) for r in a}) == 6
    dist = np.array([[0.0, 1, 5], [1, 0, 4], [5, 4, 0]])
    assert greedy_cover(np.array([0.4, 0.4, 0.2]), dist, 2) == [1, 2]


def test_pooled_heads_keep_whole_modes_and_a_copy_adds_nothing():
    rng = np.random.default_rng(0)
    modes = rng.normal(size=(1, 6, 3, 30, 2)) * 5.0  # one head's six joint modes
    probs = rng.dirichlet(np.ones(6), size=1)
    scored = np.array([True, True, False])
    same_m, same_p = pooled_cover(modes, probs, scored)
    assert np.array_equal(same_m, modes[0]) and np.array_equal(same_p, probs[0])
    twice_m, twice_p = pooled_cover(np.concatenate([modes, modes]), np.concatenate([probs,
                                                                                    probs]), scored)
    key = lambda ms: sorted(tuple(np.round(m[:, -1].ravel(), 9)) for m in ms)
    assert key(twice_m) == key(modes[0]) and np.isclose(twice_p.sum(), 1.0)
    other = modes.copy()
    other[0, 0] += 100.0  # the second head puts its likeliest mode far from all the first's
    probs2 = np.array([[0.9] + [0.02] * 5])
    pooled, _ = pooled_cover(np.concatenate([modes, other]), np.concatenate([probs, probs2]),
                             scored)
    assert any(np.array_equal(m, other[0, 0]) for m in pooled)


def test_the_joint_head_starts_at_its_anchors_and_learns():
    import torch

    from models.joint_net import JointConfig, JointNet, case_inputs, joint_loss
    from training.joint import collate
    c, m = _case(3), _marginals(3)
    anchor = product_top(m, 6)
    x = case_inputs(c, m.modes, m.probs, anchor)
    x["gt"] = x["marg"][:, 0].copy()
    torch.manual_seed(0)
    net = JointNet(JointConfig(anchor_gain=30.0))
    feat, marg, gt, mask, anc, ctx, game, pairs = collate([x])
    assert ctx is None and game is None and pairs is None  # (no encodings, no readings)
    traj, logits, pick = net(feat, marg, mask, anc)
    assert traj.shape == (1, 6, 3, FUTURE, 2) and logits.shape == (1, 6)
    # a scene mode starts at its anchors' marginal modes (the residual starts at zero)
    want = marg[0, torch.arange(3), anc[0, 0]]
    assert torch.allclose(traj[0, 0], want, atol=1e-3)
    loss, best = joint_loss(traj, logits, gt, mask)
    assert loss.item() > 0 and best.shape == (1,)
    with_pick, _ = joint_loss(traj, logits, gt, mask, pick, marg)
    assert with_pick.item() > loss.item()
    with_pick.backward()  # the choice's cross-entropy reaches the choice head
    assert net.pick.weight.grad.abs().sum() > 0


def test_the_joint_head_reads_the_encodings_when_configured():
    import torch

    from models.joint_net import JointConfig, JointNet, case_inputs, predict_joint
    from training.joint import collate
    c, m = _case(3), _marginals(3)
    anchor = product_top(m, 6)
    enc = np.random.default_rng(2).normal(size=(3, 16)).astype(np.float32)
    x = case_inputs(c, m.modes, m.probs, anchor, enc)
    x["gt"] = x["marg"][:, 0].copy()
    feat, marg, gt, mask, anc, ctx, *_ = collate([x])
    assert ctx.shape == (1, 3, 16)
    torch.manual_seed(0)
    net = JointNet(JointConfig(context=16)).eval()
    net.residual[2].weight.data.normal_()  # (a residual that shows what the head read)
    with torch.no_grad():
        a = net(feat, marg, mask, anc, ctx)[0]
        b = net(feat, marg, mask, anc, ctx * 0 + 1)[0]
    assert not torch.allclose(a, b)
    with pytest.raises(ValueError, match="encodings"):
        predict_joint(net, c, m.modes, m.probs, anchor)
    modes, probs = predict_joint(net, c, m.modes, m.probs, anchor, enc)
    assert modes.shape == (6, 3, FUTURE, 2) and np.isclose(probs.sum(), 1)


def test_the_game_reads_every_two_drivers_unsafe_mode_pairs():
    from planner.game.config import PlannerConfig
    from planner.joint.case_pairs import mode_readings
    modes, probs, present = _crossing()
    single, unsafe = mode_readings(modes, probs, present, PlannerConfig(), pairs=True)
    assert np.array_equal(single, mode_readings(modes, probs, present, PlannerConfig()))
    assert unsafe.shape == (3, 3, 2, 2) and unsafe[0, 1].tolist() == [[True, False],
                                                                       [False, False]]
    assert np.array_equal(unsafe, unsafe.transpose(1, 0, 3, 2)) and not unsafe[2].any()
    want = np.einsum("abkl,bl->ak", unsafe, probs)  # each mode's expected encounters
    assert np.allclose(single[:, :2], want)


def _pair_inputs(n: int, seed: int = 0):
    """A case of ``n`` drivers' inputs with random unsafe mode pairs (symmetric)."""
    from models.joint_net import case_inputs
    c, m = _case(n), _marginals(n, seed=seed)
    u = np.random.default_rng(seed).random((n, n, 6, 6)) < 0.3
    u = u | u.transpose(1, 0, 3, 2)
    u[np.arange(n), np.arange(n)] = False
    x = case_inputs(c, m.modes, m.probs, product_top(m, 6), pairs=u)
    x["gt"] = x["marg"][:, 0].copy()
    return x


def test_the_joint_head_starts_without_the_pairs_and_steers_its_choice_by_them():
    import torch

    from models.joint_net import JointConfig, JointNet
    from training.joint import collate
    feat, marg, gt, mask, anc, _, _, pairs = collate([_pair_inputs(3), _pair_inputs(5, 1)])
    assert pairs.shape == (2, 5, 5, 6, 6) and not pairs[0, 3:].any()  # (padded)
    torch.manual_seed(0)
    plain = JointNet(JointConfig()).eval()
    net = JointNet(JointConfig(pairs=True)).eval()
    missing = net.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert missing and all(k.startswith("pair.") for k in missing)
    with torch.no_grad():
        a, _, pick_a = plain(feat, marg, mask, anc)
        b, _, pick_b = net(feat, marg, mask, anc, pairs=pairs)
        assert torch.allclose(a, b, atol=1e-5) and torch.isfinite(b).all()
        for w in (net.pair.scene.weight, net.pair.within.weight):
            w.normal_()  # (biases that change the attention: eval as trained, finite)
        c = net(feat, marg, mask, anc, pairs=pairs)[0]
        assert torch.isfinite(c).all() and not torch.allclose(b, c)
        assert torch.allclose(c, net.train()(feat, marg, mask, anc, pairs=pairs)[0],
                              atol=1e-5)
        net.eval()
        net.pair.avoid.fill_(-20.0)  # a mode that meets the others' anchored ones: avoided
        pick = torch.softmax(net(feat, marg, mask, anc, pairs=pairs)[2], -1)
    onehot = torch.nn.functional.one_hot(anc, 6).float()
    meets = torch.einsum("zabkl,zjbl->zjak", pairs, onehot) > 0  # [B, J, N, 6]
    ok = mask[:, None, :, None] & (~meets).any(-1, keepdim=True)
    assert pick[meets & ok].max() < 1e-3 and pick[meets & ok].max() < pick_b.softmax(-1)[
        meets & ok].max()
    from models.joint_net import predict_joint
    c, m = _case(3), _marginals(3)
    with pytest.raises(ValueError, match="unsafe mode pairs"):
        predict_joint(net, c, m.modes, m.probs, product_top(m, 6))


def test_evaluate_joint_multi_agent_json(busy_dataset, capsys):
    from phmcts.commands.cli import main
    code = main(["evaluate-joint", "--protocol", "multi-agent", "--data-root",
                 str(busy_dataset), "--scenario", "SYN_Roundabout", "--split", "all",
                 "--cases", "3", "--json", "--per-case"])
    out, err = capsys.readouterr()
    assert code == 0, err
    doc = json.loads(out)
    assert doc["protocol"] == "multi-agent" and doc["cases"] >= 1
    assert len(doc["per_case"]) == doc["cases"]
    each = [c["scores"]["learned"]["minJointFDE"] for c in doc["per_case"]]
    assert np.isclose(np.mean(each), doc["methods"]["learned"]["minJointFDE"]["mean"])
    _check_the_folds_pooling(doc)
    _check_the_heads_pairing(doc)
    for method in ("product", "cover_only", "learned"):
        assert set(doc["methods"][method]) >= {"minJointFDE", "consistent_minJointMR"}
        assert {"mean", "ci95", "n"} <= set(doc["methods"][method]["minJointFDE"])
    assert set(doc["differences"]["learned_minus_cover_only"]["minJointFDE"]) == {"mean",
                                                                                  "ci95"}
    from models.joint_net import load_joint
    from phmcts.wiring.adapters import DEFAULT_GAME_JOINT
    assert doc["heads"]["game_taught"] == [p.name for p in DEFAULT_GAME_JOINT]
    assert doc["heads"]["ensemble"] == "ensemble_ft_ma.pt"  # (the marginals' provenance)
    assert all(load_joint(p)[0].cfg.pairs for p in DEFAULT_GAME_JOINT)  # (taught the pairs)
    from models.checkpoint import read_checkpoint
    from phmcts.wiring.adapters import DEFAULT_CHECKPOINT, DEFAULT_JOINT
    marginal = set(read_checkpoint(DEFAULT_CHECKPOINT)["meta"]["scenarios"])
    first = set(load_joint(DEFAULT_JOINT[0])[1]["scenarios"])
    for p in DEFAULT_JOINT + DEFAULT_GAME_JOINT:  # alike, and on a layout the marginals never saw
        learned_on = set(load_joint(p)[1]["scenarios"])
        assert learned_on > marginal and learned_on == first


def _script(name):
    import importlib.util
    from pathlib import Path
    path = Path(__file__).parents[1] / "docs" / "results" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _check_the_heads_pairing(doc):
    """docs/results/heads_compare.py: a run against itself differs by 0; against a copy
    whose learned scores are 1 higher, by -1 on learned and 0 on game_taught; each run's
    own game_taught − learned is its summary's."""
    pair = _script("heads_compare")
    other = json.loads(json.dumps(doc))
    for c in other["per_case"]:
        c["scores"]["learned"]["minJointFDE"] += 1.0
    f = "minJointFDE"
    across = pair.paired(pair.scores(doc, "learned", f), pair.scores(other, "learned", f))
    assert np.isclose(across["mean"], -1.0) and across["n"] == doc["cases"]
    same = pair.paired(pair.scores(doc, "game_taught", f), pair.scores(other, "game_taught", f))
    assert same["mean"] == 0.0
    within = pair.paired(pair.scores(doc, "game_taught", f), pair.scores(doc, "learned", f))
    assert np.isclose(within["mean"], doc["differences"]["game_taught_minus_learned"][f]["mean"])
    text = pair.report([(doc, other)], ("a", "b"))
    assert "-1.000 ± 0.000" in text and "## consistent_minJointMR" in text


def _check_the_folds_pooling(doc):
    """docs/results/adapt_folds.py: one run pooled is that run's paired difference; two
    runs over the same cases pool to their per-case average."""
    folds = _script("adapt_folds")
    one = folds.pooled([doc], "learned", "cover_only", "minJointFDE")
    assert np.isclose(one["mean"], doc["differences"]["learned_minus_cover_only"][
        "minJointFDE"]["mean"]) and one["n"] == doc["cases"]
    level = folds.pooled([doc], "learned", None, "minJointFDE")["mean"]
    assert np.isclose(level, doc["methods"]["learned"]["minJointFDE"]["mean"])
    other = json.loads(json.dumps(doc))
    for c in other["per_case"]:
        c["scores"]["learned"]["minJointFDE"] += 1.0
    two = folds.pooled([doc, other], "learned", "cover_only", "minJointFDE")
    assert np.isclose(two["mean"], one["mean"] + 0.5) and two["n"] == doc["cases"]
    file = doc["per_case"][0]["case"]["file"]
    some = folds.pooled([doc], "learned", "cover_only", "minJointFDE", {file})
    assert some["n"] == sum(c["case"]["file"] == file for c in doc["per_case"])


def test_the_game_filters_unsafe_candidates_and_prefers_progress():
    from planner.game.config import PlannerConfig
    from planner.joint.rescore import game_select, game_weights, unsafe
    cfg = PlannerConfig()
    c = _case(3, gap=5.0)
    go = c.future.copy()  # all drive on at 5 m/s
    slow = go.copy()
    slow[1] = slow[1][:1].repeat(FUTURE, 0)  # the second stops at once
    crash = go.copy()
    crash[2] = crash[1] + [0.0, 0.5]  # the third drives into the second
    modes = np.stack([go, slow, crash])
    start, psi = c.xy[:, HISTORY - 1], c.psi[:, HISTORY - 1]
    assert unsafe(modes, start, psi, c.sizes, cfg).tolist() == [False, False, True]
    present = (start, psi, c.speed[:, HISTORY - 1], c.sizes)
    w = game_weights(modes, np.ones(3) / 3, present, cfg)
    assert w[2] == 0 and w[0] > w[1] > 0
    assert game_select(modes, np.ones(3) / 3, present, c.scored, cfg, k=2) == [0, 1]
    assert game_select(modes, np.ones(3) / 3, present, c.scored, cfg, k=6) == [0, 1, 2]
    from planner.joint.rescore import game_repair
    own = np.stack([crash, slow])  # a predictor's two modes, the first unsafe
    fixed = game_repair(own, modes, np.ones(3) / 3, present, cfg)
    assert np.array_equal(fixed[0], go) and np.array_equal(fixed[1], slow)
    clean = own[1:]  # no unsafe mode: nothing changes
    assert game_repair(clean, modes, np.ones(3) / 3, present, cfg) is clean


def test_the_game_over_pooled_heads_drops_the_mode_that_collides():
    from phmcts.wiring.multi_agent import game_pooled
    c = _case(3, gap=5.0)
    ahead = np.arange(1, 7)[:, None, None, None] * np.array([0.5, 0.0])  # six variants
    head_a = c.future[None] + ahead * np.linspace(0, 1, FUTURE)[None, None, :, None]
    head_b = head_a.copy()
    head_b[0, 2] = head_b[0, 1] + [0.0, 0.5]  # its likeliest mode drives 2 into 1
    modes = np.stack([head_a, head_b])  # [2, 6, 3, 30, 2]
    probs = np.array([[1 / 6] * 6, [0.9] + [0.02] * 5])
    crash = head_b[0]
    plain, _ = pooled_cover(modes, probs, c.scored)
    chosen = game_pooled(c, (modes, probs))
    assert any(np.array_equal(m, crash) for m in plain)
    assert chosen.shape == (6, 3, FUTURE, 2)
    assert not any(np.array_equal(m, crash) for m in chosen)
    pool = modes.reshape(-1, 3, FUTURE, 2)
    assert all(any(np.array_equal(m, p) for p in pool) for m in chosen)


def _crossing():
    """Marginals of three drivers, two modes each (on, stopped): 0 eastwards and 1
    northwards through the origin at 5 m/s, 1 a little later; 2 far away. ``(modes [3,
    2, 30, 2], probs [3, 2], present)``."""
    t = (np.arange(FUTURE) + 1) * 0.1
    start = np.array([[-10.0, 0.0], [0.0, -12.0], [100.0, 100.0]])
    way = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    on = start[:, None] + 5.0 * t[None, :, None] * way[:, None]
    stop = np.repeat(start[:, None], FUTURE, 1) + 1e-3 * t[None, :, None] * way[:, None]
    modes = np.stack([on, stop], 1)
    probs = np.array([[0.7, 0.3], [0.6, 0.4], [0.5, 0.5]])
    present = (start, np.array([0.0, np.pi / 2, 0.0]), np.full(3, 5.0),
               np.tile([4.5, 1.8], (3, 1)))
    return modes, probs, present


def test_the_pair_game_replaces_only_the_interacting_pair():
    from planner.game.config import PlannerConfig
    from planner.joint.case_pairs import game_pairs, interacting_pairs, leader_first
    cfg = PlannerConfig()
    modes, probs, present = _crossing()
    pairs = interacting_pairs(modes, probs, present, cfg)
    assert [(a, b) for a, b, _ in pairs] == [(0, 1)]
    assert pairs[0][2].tolist() == [[True, False], [False, False]]  # both on: a crash
    assert leader_first(modes, probs, 0, 1) and not leader_first(modes, probs, 1, 0)
    # a joint predictor's two scene modes: both drive on, and all stopped
    scene = np.stack([modes[:, 0], modes[:, 1]])
    out = game_pairs(scene, modes, probs, present, cfg)
    assert np.array_equal(out[:, 2], scene[:, 2])  # the driver outside the pair: kept
    pair_choices = {tuple(int(np.argmin(np.abs(out[j, i] - modes[i]).sum((1, 2))))
                         for i in (0, 1)) for j in range(2)}
    assert len(pair_choices) == 2 and (0, 0) not in pair_choices  # the crash is gone
    clean = np.stack([modes[:, 1], modes[:, 1]])
    far = modes.copy()
    far[1] += 50.0  # no pair interacts: nothing changes
    assert np.array_equal(game_pairs(clean, far, probs, present, cfg), clean)


def test_the_pairs_unsafe_mode_pairs_are_read_row_by_the_first():
    from planner.game.config import PlannerConfig
    from planner.joint.case_pairs import interacting_pairs
    modes, probs, present = _crossing()
    modes[0, 1] = np.minimum(modes[0, 0], 0.0)  # 0's second mode halts on the crossing
    (a, b, bad), = interacting_pairs(modes, probs, present, PlannerConfig())
    assert (a, b) == (0, 1) and bad.tolist() == [[True, False], [True, False]]


def test_a_pair_mode_that_meets_an_outsider_counts_as_a_clash():
    from planner.game.config import PlannerConfig
    from planner.joint.case_pairs import _clashes
    modes, probs, (start, psi, v0, sizes) = _crossing()
    start = start.copy()
    start[2] = [0.0, 0.0]  # the third parked where 0 passes
    parked = np.repeat(start[2][None], FUTURE, 0)
    scene = np.stack([modes[:, 1], modes[:, 1]])
    scene[:, 2] = parked
    game = np.stack([np.stack([modes[0, 0], modes[1, 1]]),  # 0 drives on, into it
                     np.stack([modes[0, 1], modes[1, 1]])])  # both stay
    hit = _clashes(scene, game, (0, 1), (start, psi, v0, sizes), PlannerConfig())
    assert hit.tolist() == [[True, False], [True, False]]


def test_train_joint_writes_heads_that_evaluate_joint_reads(busy_dataset, tmp_path, capsys):
    from phmcts.commands.cli import main
    from models.joint_net import load_joint
    heads = {}
    for name, extra in (("plain", ["--no-context"]), ("taught", ["--game-readings"]),
                        ("paired", ["--game-readings", "--pair-readings"])):
        out = tmp_path / f"{name}.pt"
        code = main(["train-joint", "--data-root", str(busy_dataset), "--scenario",
                     "SYN_Roundabout", "--epochs", "1", "--stride", "40", "--out", str(out),
                     "--json", *extra])
        doc = json.loads(capsys.readouterr().out, parse_constant=pytest.fail)  # (no NaN)
        assert code == 0 and out.exists() and doc["train_cases"] >= 1
        heads[name] = load_joint(out)[0].cfg
    assert heads["plain"].context == 0 and heads["plain"].game == 0
    assert heads["taught"].context == 384 and heads["taught"].game == 12
    assert heads["paired"].pairs and not heads["taught"].pairs
    code = main(["evaluate-joint", "--protocol", "multi-agent", "--data-root",
                 str(busy_dataset), "--scenario", "SYN_Roundabout", "--split", "all",
                 "--cases", "2", "--joint-checkpoint", str(tmp_path / "plain.pt"),
                 "--game-checkpoint", f"{tmp_path / 'taught.pt'},{tmp_path / 'paired.pt'}",
                 "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0 and "game_taught_minus_learned" in doc["differences"]
    assert doc["heads"]["game_taught"] == ["taught.pt", "paired.pt"]
    pair = ",".join([str(tmp_path / "plain.pt"), str(tmp_path / "taught.pt")])
    code = main(["evaluate-joint", "--protocol", "multi-agent", "--data-root",
                 str(busy_dataset), "--scenario", "SYN_Roundabout", "--split", "all",
                 "--cases", "2", "--joint-checkpoint", pair, "--json"])
    ens = json.loads(capsys.readouterr().out)
    assert code == 0 and ens["methods"]["learned"]["minJointFDE"]["n"] == 2
    assert ens["heads"]["learned"] == ["plain.pt", "taught.pt"]
    assert set(ens["changed_cases"]) == {"game_rescored", "game_pooled", "game_pairs"}


def test_train_joint_refuses_a_bad_option_at_once(busy_dataset, tmp_path, capsys):
    from phmcts.commands.cli import main
    out = tmp_path / "bad.pt"
    code = main(["train-joint", "--data-root", str(busy_dataset), "--final-weight", "-1",
                 "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "final_weight" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_train_joint_fine_tunes_a_head_on_chosen_files(busy_dataset, tmp_path, capsys):
    """--init starts from a trained head (its readings), --files picks the files."""
    import torch

    from phmcts.commands.cli import main
    from models.joint_net import load_joint
    base, tuned = tmp_path / "base.pt", tmp_path / "tuned.pt"
    common = ["train-joint", "--data-root", str(busy_dataset), "--scenario",
              "SYN_Roundabout", "--epochs", "1", "--stride", "40", "--json"]
    assert main(common + ["--files", "0", "--no-context", "--pair-readings",
                          "--out", str(base)]) == 0
    capsys.readouterr()
    assert main(common + ["--files", "1", "--init", str(base), "--lr", "1e-4",
                          "--out", str(tuned)]) == 0
    assert json.loads(capsys.readouterr().out)["train_cases"] >= 1
    (a, _), (b, meta) = load_joint(base), load_joint(tuned)
    assert b.cfg == a.cfg and b.cfg.pairs and b.cfg.context == 0
    assert meta["files"] == [1] and meta["init"] == str(base)
    assert meta["train_config"]["lr"] == 1e-4
    assert any(not torch.equal(a.state_dict()[k], v) for k, v in b.state_dict().items())
    for bad, says in ((["--files", "1", "--init", str(tuned), "--game-readings"], "readings"),
                      (["--files", "9"], "9"),
                      (["--files", "1", "--scenario", "SYN_Roundabout,SYN_Roundabout"],
                       "exactly one")):
        out = tmp_path / "bad.pt"
        assert main(common + bad + ["--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert says in err and len(err.strip().splitlines()) == 1 and not out.exists()


def test_the_pairs_protocol_refuses_the_multi_agent_options(busy_dataset, capsys):
    from phmcts.commands.cli import main
    for extra in (["--per-case"], ["--joint-checkpoint", "checkpoints/joint_ft_ma.pt"]):
        code = main(["evaluate-joint", "--data-root", str(busy_dataset), "--scenario",
                     "SYN_Roundabout", "--heuristic", "noisy-gt", *extra])
        err = capsys.readouterr().err
        assert code == 2 and extra[0] in err and "multi-agent" in err
        assert len(err.strip().splitlines()) == 1


def test_evaluate_joint_multi_agent_names_the_files_it_scored(busy_dataset, capsys):
    from phmcts.commands.cli import main
    common = ["evaluate-joint", "--protocol", "multi-agent", "--data-root",
              str(busy_dataset), "--scenario", "SYN_Roundabout", "--cases", "1", "--json"]
    assert main(common + ["--files", "0"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["files"] == [0] and doc["split"] is None
    assert main(common + ["--files", "0,7"]) == 2  # (no file 7: one line, no work)
    err = capsys.readouterr().err
    assert "vehicle_tracks_007" in err and len(err.strip().splitlines()) == 1
