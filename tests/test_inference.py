"""Algorithm 3 on hand-made likelihoods, the soft action matching, and closed-loop
invariants (time step, no teleporting, speeds within bounds)."""

import numpy as np
import pytest

from planner.loop.closed_loop import PRESETS, LoopHeuristic, SimConfig, simulate
from planner.game.config import PlannerConfig
from planner.inference.inference import (
    LAWS,
    GammaEstimator,
    InferenceConfig,
    RankLaw,
    evidence,
    expected_ranks,
    rank_law,
)


def _values(gammas):
    """``R [M, A]`` like the searched values, ``R = g E_O + (1 - g) E_E``: the opponent's
    egoism is highest for the hardest acceleration (action 5), the ego's when the
    opponent brakes hardest (action 0), both concave, so a candidate ``g`` prefers
    action ``5 g``: each gamma ranks the actions its own way."""
    j = np.arange(6.0)
    e_opp, e_ego = 1 - (j - 5) ** 2 / 25, 1 - j ** 2 / 25
    return np.array([g * e_opp + (1 - g) * e_ego for g in gammas])


def test_posterior_concentrates_on_the_generating_gamma():
    rng = np.random.default_rng(0)
    actions = PlannerConfig().actions
    for true_gamma in (0.2, 0.8):
        est = GammaEstimator(InferenceConfig())
        values = _values(est.gammas)
        k = int(np.argmin(np.abs(est.gammas - true_gamma)))
        law = est.policy(values)[k]  # the generating gamma's action law
        for _ in range(40):
            a_obs = actions[rng.choice(len(actions), p=law)] + rng.normal(0, 0.3)
            est.update(est.likelihood(values, actions, a_obs))
            assert est.weights.sum() == pytest.approx(1.0)
        assert abs(est.estimate - true_gamma) <= 0.1


def test_policy_is_scale_free_and_skips_unavailable_actions():
    est = GammaEstimator(InferenceConfig(candidates=(0.0, 1.0)))
    v = np.array([[0.1, 0.2, 0.3, np.nan, 0.0, 0.05],
                  [10.0, 20.0, 30.0, np.nan, 0.0, 5.0]])  # same order, 100x the scale
    pi = est.policy(v)
    np.testing.assert_allclose(pi[0], pi[1])
    assert pi[0, 3] == 0 and pi[0].sum() == pytest.approx(1.0)
    assert pi[0, 2] == pytest.approx(pi[0, 1] * np.exp(1 / 0.3))  # rank 0 vs 1, T = 0.3
    lik = est.likelihood(np.array([v[0], [np.nan] * 6]), PlannerConfig().actions, 0.0)
    assert lik[1] == pytest.approx(lik[0])  # a pruned candidate never gains


def test_observation_outside_the_action_set():
    est = GammaEstimator()
    values = _values(est.gammas)
    lik = est.likelihood(values, PlannerConfig().actions, -9.0)  # far below -3
    assert np.all(np.isfinite(lik)) and lik.max() > 0
    before = est.estimate
    est.update(lik)
    assert est.estimate < before  # a hard brake reads as courtesy
    assert est.weights.sum() == pytest.approx(1.0)


def test_identical_preferences_carry_no_evidence():
    est = GammaEstimator()
    same = np.tile(np.linspace(0.1, 0.6, 6), (len(est.gammas), 1))
    lik = est.likelihood(same, PlannerConfig().actions, 2.0)
    np.testing.assert_allclose(lik, lik[0])
    est.update(lik)
    assert est.estimate == pytest.approx(0.5)


def test_differences_within_the_search_noise_carry_no_evidence():
    est = GammaEstimator(InferenceConfig(candidates=(0.0, 1.0)))
    v = np.array([[0.5000, 0.5005, 0.3, 0.2, 0.1, 0.0],
                  [0.5005, 0.5000, 0.3, 0.2, 0.1, 0.0]])  # opposite order, 0.0005 apart
    noisy = np.full_like(v, 0.01)  # ... but each value is only known to 0.01
    lik = est.likelihood(v, PlannerConfig().actions, -3.0, noisy)
    assert lik[0] == pytest.approx(lik[1], rel=0.15)  # a likelihood ratio near 1
    exact = np.full_like(v, 1e-5)  # known to 0.00001: the order is the evidence
    lik = est.likelihood(v, PlannerConfig().actions, -3.0, exact)
    assert lik[1] > 5 * lik[0]


def test_expected_ranks_against_sampling():
    rng = np.random.default_rng(1)
    r = np.array([[0.3, 0.31, 0.2, np.nan]])
    se = np.array([[0.01, 0.02, 0.05, 0.01]])
    draws = r[0, :3] + rng.normal(size=(200_000, 3)) * se[0, :3]
    mc = (draws[:, None, :] > draws[:, :, None]).sum(2).mean(0)
    got = expected_ranks(r, se)[0]
    np.testing.assert_allclose(got[:3], mc, atol=0.01)
    assert np.isnan(got[3])
    np.testing.assert_allclose(expected_ranks(r, np.zeros_like(r))[0, :3], [1, 0, 2])


def test_evidence_is_the_share_of_spread_beyond_noise():
    spread = np.array([0.50, 0.45, 0.30, np.nan, 0.20, 0.10])
    assert evidence(spread, np.full(6, 0.001)) > 0.99
    flat = np.array([0.8160, 0.8165, 0.8162, 0.8158, 0.8163, 0.8161])
    assert evidence(flat, np.full(6, 0.002)) == 0.0  # all noise
    d2, se2 = np.var(spread[np.isfinite(spread)], ddof=1), 0.1 ** 2
    assert evidence(spread, np.full(6, 0.1)) == pytest.approx(1 - se2 / d2)
    assert evidence(np.array([0.5, np.nan, np.nan, np.nan, np.nan, np.nan]),
                    np.full(6, 0.01)) == 0.0  # one action: nothing to tell apart


def test_a_weighted_update_counts_that_share_of_the_observation():
    lik = np.linspace(0.1, 1.0, 11)
    full, half, none = GammaEstimator(), GammaEstimator(), GammaEstimator()
    full.update(lik)
    half.update(lik, 0.5)
    none.update(lik, 0.0)
    np.testing.assert_allclose(half.log_w - half.log_w.max(),
                               0.5 * (full.log_w - full.log_w.max()))
    assert none.estimate == pytest.approx(0.5)
    with pytest.raises(ValueError):
        GammaEstimator().update(lik, 1.5)


def test_a_stopped_opponent_explains_any_braking():
    est = GammaEstimator(InferenceConfig(candidates=(0.0, 1.0)))
    v = np.array([[0.9, 0.5, 0.4, 0.3, 0.2, 0.1],    # prefers braking hard
                  [0.3, 0.4, 0.5, 0.9, 0.2, 0.1]])   # prefers holding, then braking
    shown = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 2.0])  # at 0 m/s every brake reads 0
    lik = est.likelihood(v, shown, 0.0)
    assert lik[0] == pytest.approx(lik[1])
    assert est.likelihood(v, PlannerConfig().actions, 0.0)[1] > lik[1]  # moving: it tells


def test_pruned_candidates_are_not_searched():
    est = GammaEstimator(InferenceConfig(prune=1e-3))
    assert est.live.all()
    lik = np.ones(11)
    lik[:3] = 1e-6
    est.update(lik)
    assert not est.live[:3].any() and est.live[3:].all()


def test_each_mode_has_its_law_and_a_rank_law_overrides_it():
    for mode, law in LAWS.items():
        assert InferenceConfig(searches=mode).rank == law
    c = InferenceConfig(searches="candidates", rank=RankLaw(0.5))
    assert (c.rank.temperature, c.rank.pool_width) == (0.5, 0.0)
    with pytest.raises(TypeError):
        InferenceConfig(rank=(0.3, 0.0, 0.0))


def test_a_pooled_law_is_the_kernel_mean_of_the_searched_laws():
    gammas = np.round(np.linspace(0, 1, 11), 2)
    rng = np.random.default_rng(4)
    ranks = rng.uniform(0, 5, (1, 11, 6))
    ranks[0, 4] = np.nan  # candidate 0.4 not searched (pruned)
    own = rank_law(ranks, gammas, 0.2)
    assert np.isnan(own[0, 4]).all()
    pooled = rank_law(ranks, gammas, 0.2, width=0.1)
    w = np.exp(-0.5 * ((gammas - 0.4) / 0.1) ** 2)
    w[4] = 0.0
    np.testing.assert_allclose(pooled[0, 4], w @ np.nan_to_num(own[0]) / w.sum())
    np.testing.assert_allclose(pooled.sum(2), 1.0)
    # a pruned candidate's likelihood is its neighbours' law's, not the others' smallest
    est = GammaEstimator(InferenceConfig(rank=RankLaw(0.2, 0.1)))
    acts = PlannerConfig().actions
    values = np.where(np.isfinite(ranks[0]), -ranks[0], np.nan)
    se = np.zeros_like(values)
    pooled = rank_law(expected_ranks(values, se)[None], gammas, 0.2, width=0.1)
    lik = est.likelihood(values, acts, acts[2], se)
    assert lik[4] == pytest.approx(pooled[0, 4] @ est.match(acts, acts[2]))
    assert lik[4] > np.delete(lik, 4).min()


def test_a_lapse_bounds_what_one_observation_can_tell():
    est = GammaEstimator(InferenceConfig(rank=RankLaw(0.01, 0.0, 0.05)))
    values = _values(est.gammas)
    acts = PlannerConfig().actions
    for a in acts:
        lik = est.likelihood(values, acts, a)
        assert lik.max() / lik.min() <= (1 - 0.05 + 0.05 / 6) / (0.05 / 6) + 1e-9
    sharp = GammaEstimator(InferenceConfig(rank=RankLaw(0.01)))
    lik = sharp.likelihood(values, acts, acts[0])
    assert lik.max() / lik.min() > 1e6  # without it, one action can all but rule out a gamma


def test_bad_inference_inputs():
    with pytest.raises(ValueError):
        RankLaw(0.3, 0.0, 1.0)
    with pytest.raises(ValueError):
        RankLaw(0.3, -0.1)
    with pytest.raises(ValueError):
        RankLaw(0.0)
    with pytest.raises(ValueError):
        InferenceConfig(candidates=(0.5,))
    with pytest.raises(ValueError):
        InferenceConfig(prior=(1.0, 2.0))
    with pytest.raises(ValueError):
        InferenceConfig(window=0)
    with pytest.raises(ValueError):
        InferenceConfig(searches="all")
    with pytest.raises(ValueError):
        InferenceConfig(prune=1.0)
    with pytest.raises(ValueError):
        LoopHeuristic("learned")  # needs a predictor
    with pytest.raises(ValueError):
        LoopHeuristic("noisy-plan")
    with pytest.raises(ValueError):
        GammaEstimator().policy(np.zeros((3, 6)))
    est = GammaEstimator()
    with pytest.raises(ValueError):
        est.update(np.ones(3))
    with pytest.raises(ValueError):
        est.update(np.full(11, np.nan))


def test_closed_loop_invariants(synthetic_scene):
    from data.mining import mine_pairs
    from data.scene import build_scene
    from phmcts.wiring import planning
    table = synthetic_scene.tracks()
    scene = build_scene(table, mine_pairs(table, 0, synthetic_scene.road_map)[0],
                        synthetic_scene.road_map)
    ego, opp = planning.agents(scene, *PRESETS["both-egoistic"])
    cfg = PlannerConfig()
    sim = SimConfig(duration_s=2.0, iterations=1500)
    r = simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), cfg, sim,
                 LoopHeuristic("noisy-gt"), 0)
    np.testing.assert_allclose(np.diff(r.t), 0.1)
    assert len(r.t) == 21
    assert np.all((r.v >= 0) & (r.v <= scene.speed_limit_mps + 1e-9))
    assert np.all(np.diff(r.s, axis=0) >= -1e-9)  # never backwards
    step = np.hypot(*np.diff(r.xy, axis=0).transpose(2, 0, 1))
    assert np.all(step <= scene.speed_limit_mps * 0.1 + 0.3)  # no teleporting
    assert set(np.unique(r.a[:-1])) <= set(cfg.actions)
    assert not r.collision and r.min_distance_m > 0
    again = simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), cfg, sim,
                     LoopHeuristic("noisy-gt"), 0)
    np.testing.assert_array_equal(again.s, r.s)
    assert r.inferred_xy.shape == r.predicted_xy.shape == (21, cfg.horizon, 2)
    assert np.isfinite(r.inferred_xy[:-1]).all() and np.isnan(r.inferred_xy[-1]).all()
    assert np.all((r.evidence[:-1] >= 0) & (r.evidence[:-1] <= 1)) and np.isnan(r.evidence[-1])
    for name in ("ego_step_ms", "opponent_step_ms", "inference_ms"):
        assert len(r.timing[name]) == 20 and np.all(r.timing[name] > 0)
    assert np.all(r.timing["ego_step_ms"] >= r.timing["inference_ms"])
    summary = r.timing_summary()
    assert summary["ego_step_ms"]["p99"] >= summary["ego_step_ms"]["median"] > 0
    # the ego's plan starts where the opponent is: its first inferred point is one
    # planning step (0.5 s) of travel away at most
    reach = np.hypot(*(r.inferred_xy[:-1, 0] - r.xy[:-1, 1]).T)
    assert np.all(reach <= scene.speed_limit_mps * cfg.dt + 0.5)


def test_joint_errors_in_the_loop_by_hand():
    from planner.loop.closed_loop import SimResult
    n, horizon, stride = 12, 2, 5  # 1.1 s at 0.1 s; two 0.5 s planning steps
    xy = np.zeros((n, 2, 2))
    xy[:, 1, 0] = np.arange(n)  # the opponent moves 1 m per step along x
    inferred = np.full((n, horizon, 2), np.nan)
    predicted = np.full((n, horizon, 2), np.nan)
    inferred[:2] = [[[5, 0], [10, 0]], [[6, 0], [11, 0]]]  # exact
    predicted[:2] = [[[5, 3], [10, 4]], [[6, 3], [11, 4]]]  # 3 m, then 4 m off
    z = np.zeros(n)
    r = SimResult(np.arange(n) * 0.1, z, z, z, xy, z, z[:, None], (0.5, 0.5), inferred,
                  predicted, False, 1.0, (0,), (0.0, 0.0))
    assert r.first_through == "ego" and r.gamma_opponent == 0.5
    d = r.joint_errors(stride)
    np.testing.assert_allclose(d["inferred"], 0.0)
    np.testing.assert_allclose(d["prediction"], [[3, 4], [3, 4]])


@pytest.mark.parametrize("searches", ["estimate", "candidates"])
def test_each_search_source_gives_every_candidate_its_values(searches, synthetic_scene):
    """Each search source gives every candidate its values and errors, with lambda in
    [0, 1]; one search at the estimate gives values linear in gamma (R = gamma E_O + (1 -
    gamma) E_E)."""
    from data.mining import mine_pairs
    from data.scene import build_scene
    from phmcts.wiring import planning
    from planner.inference.sources import OpponentGame, law_source
    table = synthetic_scene.tracks()
    scene = build_scene(table, mine_pairs(table, 0, synthetic_scene.road_map)[0],
                        synthetic_scene.road_map)
    ego, opp = planning.agents(scene, *PRESETS["both-egoistic"])
    est = GammaEstimator(InferenceConfig(searches=searches, prune=0.5))
    lik = np.ones(11)
    lik[:2] = 0.1  # candidates 0 and 0.1 pruned in "candidates" mode
    est.update(lik)
    source = law_source(est.cfg, 3000)
    values, se, lam = source.decide(OpponentGame(ego, opp, PlannerConfig(), None, None, 0.0,
                                                 0), est)
    assert values.shape == se.shape == (11, 6) and 0 <= lam <= 1
    ok = np.isfinite(values)
    assert ok[2:].any(axis=1).all() and np.all(se[ok] > 0)
    if searches == "candidates":
        assert not ok[:2].any()
    else:
        assert ok.any(axis=1).all()
    if searches == "estimate":
        mid = 0.5 * (values[0] + values[10])  # linear in gamma: gamma 0.5 is the midpoint
        np.testing.assert_allclose(values[5], mid, atol=1e-12)


def test_the_record_until_a_step_is_what_the_predictor_saw(synthetic_scene):
    from data.mining import mine_pairs
    from data.prediction import Prediction
    from data.scene import build_scene
    from phmcts.wiring import planning
    table = synthetic_scene.tracks()
    scene = build_scene(table, mine_pairs(table, 0, synthetic_scene.road_map)[0],
                        synthetic_scene.road_map)
    seen = []

    def predict(who, rec):  # a standing prediction; keeps what it was shown
        seen.append((who, {k: np.array(rec[k]) for k in ("t", "s", "v", "xy", "heading")}))
        xy = np.repeat(np.asarray(rec["xy"][-1][who])[None], 30, 0)
        return Prediction(xy[None], np.ones(1), np.tile(np.eye(2), (1, 30, 1, 1)), 0.1,
                          rec["t"][-1], who)

    ego, opp = planning.agents(scene, *PRESETS["both-egoistic"])
    r = simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), PlannerConfig(),
                 SimConfig(duration_s=0.5, iterations=300), LoopHeuristic("learned", predict), 0)
    steps = [rec for who, rec in seen if who == 0]  # the warm-up probes the opponent
    assert len(steps) == len(r.t) - 1
    for k, rec in enumerate(steps):
        for key, arr in r.record_until(k).items():
            np.testing.assert_array_equal(np.asarray(arr), rec[key])


def test_the_likelihood_sums_as_a_matrix_product_bit_for_bit():
    """The closed loop plans with the estimate, so a likelihood summed in another order
    (an einsum's) changes its last bits and sends real loops down other paths: the
    per-observation likelihood is the law's matrix product with the matches, exactly."""
    from planner.inference.inference import observation_likelihood
    rng = np.random.default_rng(3)
    pi = rng.dirichlet(np.ones(6), size=(4, 11))  # [K, M, A]
    match = rng.dirichlet(np.ones(6), size=4)  # [K, A]
    lik = observation_likelihood(pi, match)
    for k in range(4):
        np.testing.assert_array_equal(lik[k], pi[k] @ match[k])
