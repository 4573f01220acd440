"""The learned law's probe: one small search of the opponent's game whose statistics the
law reads, its per-candidate inputs, the network's per-action skip and the loop's use."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planner.loop.closed_loop import LoopHeuristic, SimConfig, simulate
from planner.game.config import PlannerConfig
from planner.search.extraction import ActionStats
from planner.inference.inference import InferenceConfig, expected_ranks
from planner.inference.law import N_FEATURES, N_PROBE_ACTIONS
from planner.inference.probing import (GAMMA_INPUTS, N_PROBE, PROBE_STATS, gamma_inputs, probe,
                                       probe_block)
from tests.test_planner import _crossing


def _stats() -> ActionStats:
    nan = np.nan
    visits = np.array([10.0, 40.0, 30.0, 20.0, nan, nan])
    ego = np.array([0.50, 0.60, 0.55, 0.40, nan, nan])
    opp = np.array([0.30, 0.35, 0.45, 0.50, nan, nan])
    se = np.array([0.02, 0.01, 0.01, 0.015, nan, nan])
    split = np.array([0.03, nan, 0.0, -0.005, nan, nan])
    return ActionStats(visits, ego, opp, se, se, np.zeros(6), split, split)


def test_probe_block_layout():
    b = probe_block(_stats()).reshape(N_PROBE_ACTIONS, len(PROBE_STATS))
    assert b.shape == (6, 6) and N_PROBE == 36
    np.testing.assert_array_equal(b[:, 0], [1, 1, 1, 1, 0, 0])
    np.testing.assert_allclose(b[:4, 1], [0.1, 0.4, 0.3, 0.2])
    np.testing.assert_allclose(b[:4, 2], [0.30, 0.35, 0.45, 0.50])  # the opponent's
    np.testing.assert_allclose(b[:4, 3], [0.50, 0.60, 0.55, 0.40])
    np.testing.assert_allclose(b[:4, 4], [0.03, 0.01, 0.01, 0.015])  # split-half if larger
    assert np.all(b[4:] == 0)


def test_gamma_inputs_read_the_values_of_every_candidate():
    st = _stats()
    x = np.concatenate([np.zeros(N_FEATURES), probe_block(st)])
    gammas = np.array([0.0, 0.3, 1.0])
    u = gamma_inputs(x, gammas).reshape(3, N_PROBE_ACTIONS, len(GAMMA_INPUTS))
    for i, g in enumerate(gammas):
        r = g * st.opp + (1 - g) * st.ego  # R linear in gamma
        adv = np.clip((r[:4] - np.nanmax(r)) / 0.05, -8, 0)
        np.testing.assert_allclose(u[i, :4, 0], adv)
        assert u[i, :4, 0].max() == 0 and np.all(u[i, 4:, 0] == -8)
        noise = np.maximum(st.opp_se, np.abs(np.nan_to_num(st.opp_split)))
        se = np.sqrt((g * noise) ** 2 + ((1 - g) * noise) ** 2)
        np.testing.assert_allclose(u[i, :4, 1], expected_ranks(r[None], se[None])[0, :4])
        assert np.all(u[i, 4:, 1] == N_PROBE_ACTIONS - 1)
    # the egoistic candidate prefers the opponent's own best action, the courteous the ego's
    assert np.argmax(u[2, :, 0]) == 3 and np.argmax(u[0, :, 0]) == 1
    # one row per candidate gives the same
    np.testing.assert_allclose(gamma_inputs(np.tile(x, (3, 1)), gammas),
                               u.reshape(3, -1))


def test_probe_searches_at_its_own_gamma_whatever_the_opponent():
    ego, opp = _crossing(gamma=(1.0, 0.2))
    cfg = PlannerConfig()
    a = probe(ego, opp, cfg, None, 400, 3)
    b = probe(ego, replace(opp, gamma=0.9), cfg, None, 400, 3)
    np.testing.assert_array_equal(a.visits, b.visits)
    assert np.nansum(a.visits) > 0


def test_a_probed_law_needs_its_inputs_and_gets_them_in_the_loop(tmp_path):
    from models.law_net import LawNet, LawNetConfig, LearnedLaw, load_law, save_law
    n_state = N_FEATURES + N_PROBE
    cfg = LawNetConfig(n_features=n_state + 12, per_action=2, probe_iterations=200)
    nets = [LawNet(cfg)]
    assert nets[0].skip is not None and cfg.n_state == n_state
    path = save_law(tmp_path / "law.pt", cfg, nets, np.zeros(cfg.n_features),
                    np.ones(cfg.n_features), {})
    with pytest.raises(ValueError, match="derive"):
        LearnedLaw(*load_law(path))
    law = LearnedLaw.load(path, derive=gamma_inputs)
    assert law.probe_iterations == 200
    with pytest.raises(ValueError):
        law(np.zeros(N_FEATURES), np.linspace(0, 1, 11), 0.5)
    ego, opp = _crossing(gamma=(1.0, 0.2))
    seen = []
    sim = SimConfig(duration_s=0.3, iterations=300, inference=InferenceConfig(law="learned"))
    r = simulate(ego, opp, (40.0, 40.0), PlannerConfig(), sim, LoopHeuristic("none"), 0,
                 law=law, on_state=seen.append)
    assert len(seen) == len(r.t) - 1
    for s in seen:
        assert s.features.shape == (n_state,)
        assert s.features[N_FEATURES::len(PROBE_STATS)].sum() >= 1  # some action tried
    # the per-action inputs reach the logits: the same net without them gives another law
    blind = LearnedLaw(*load_law(path), derive=lambda f, g: np.zeros((len(g), 12)))
    x, g = seen[0].features, np.linspace(0, 1, 11)
    assert not np.allclose(law(x, g, 1.0), blind(x, g, 1.0))


def test_a_law_checkpoint_is_checked_on_load(tmp_path):
    import torch

    from models.checkpoint import CheckpointError
    from models.law_net import LawNet, LawNetConfig, LearnedLaw, save_law
    cfg = LawNetConfig(n_features=N_FEATURES)
    net = LawNet(cfg)
    with torch.no_grad():
        net.head.weight.fill_(float("nan"))
    save_law(tmp_path / "nan.pt", cfg, [net], np.zeros(N_FEATURES), np.ones(N_FEATURES), {})
    with pytest.raises(CheckpointError, match="not finite"):
        LearnedLaw.load(tmp_path / "nan.pt")
    save_law(tmp_path / "scale.pt", cfg, [LawNet(cfg)], np.zeros(N_FEATURES),
             np.full(N_FEATURES, np.inf), {})
    with pytest.raises(CheckpointError, match="finite"):
        LearnedLaw.load(tmp_path / "scale.pt")
    for bad in ({"n_features": N_FEATURES, "hidden": 2 ** 30}, {"n_features": "63"},
                {"n_features": N_FEATURES, "probe_iterations": 1.5},
                {"n_features": N_FEATURES, "layers": True}):
        torch.save({"format": "phmcts-law", "version": 1, "config": bad, "members": [],
                    "mean": torch.zeros(N_FEATURES), "scale": torch.ones(N_FEATURES)},
                   tmp_path / "bad.pt")
        with pytest.raises(CheckpointError, match="invalid law checkpoint"):
            LearnedLaw.load(tmp_path / "bad.pt")
