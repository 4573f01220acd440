"""experiment opponent-model and its analysis (opponent_law): the law against the
estimator's, the fit, the evidence and the replay."""

import json

import numpy as np
import pytest

from phmcts.commands.cli import main
from phmcts.experiments.opponent_law import FITS, Law, evidence, fit, law_likelihood, nll, replay
from phmcts.experiments.opponent_model import (
    AGAINST,
    _best_gamma,
    _records,
    loop_law,
    posterior_mean,
)
from planner.game.config import PlannerConfig
from planner.inference.inference import (LAWS, GammaEstimator, InferenceConfig, RankLaw,
                                         expected_ranks)

GAMMAS = np.round(np.linspace(0, 1, 11), 2)


def test_law_likelihood_is_the_estimators_likelihood():
    rng = np.random.default_rng(3)
    acts = np.asarray(PlannerConfig().actions)
    for law in (Law(0.3), Law(0.9), Law(0.08, 0.0, 0.13, 0.045)):
        est = GammaEstimator(InferenceConfig(rank=RankLaw(law.temperature, law.pool_width,
                                                          law.lapse)))
        for _ in range(20):
            values = rng.uniform(0, 1, (11, 6))
            se = rng.uniform(0, 0.05, (11, 6))
            values[:, rng.integers(6)] = np.nan  # an unsafe action
            if rng.uniform() < 0.5:
                values[rng.integers(11)] = np.nan  # a pruned candidate
            a_obs = rng.uniform(-3.5, 2.5)
            want = est.likelihood(values, acts, a_obs, se)
            got = law_likelihood(expected_ranks(values, se)[None],
                                 est.match(acts, a_obs)[None], law, GAMMAS)[0]
            np.testing.assert_allclose(got, want, rtol=1e-12)


def _synthetic_records(temperature: float, inertia: float, n: int, rng, width: float = 0.0,
                       lapse: float = 0.0) -> list[dict]:
    """Observations drawn from the law itself (pooled over the candidates with ``width``,
    ``lapse`` of them at random): random ranks, exact matches."""
    actions, ranks = [], []
    prev = -1
    pool = np.exp(-0.5 * ((GAMMAS - 0.3) / width) ** 2) if width else (GAMMAS == 0.3) * 1.0
    for _ in range(n):
        r = np.stack([rng.permutation(6).astype(float) for _ in GAMMAS])
        u = -r / temperature + (inertia * (np.arange(6) == prev))
        p = np.exp(u - u.max(1, keepdims=True))
        p = pool @ (p / p.sum(1, keepdims=True)) / pool.sum()
        p = (1 - lapse) * p + lapse / 6
        a = int(rng.choice(6, p=p / p.sum()))
        actions.append(a)
        ranks.append(r.tolist())
        prev = a
    match = np.eye(6)[actions].tolist()
    return [{"gammas": GAMMAS.tolist(), "gamma_opponent": 0.3, "ranks": ranks,
             "match": match, "actions": actions, "lambda": [1.0] * n, "sim_dt": 0.1}]


def test_fit_recovers_the_law_it_was_drawn_from():
    recs = _synthetic_records(0.6, 0.8, 3000, np.random.default_rng(0))
    p = fit(recs, FITS["fitted-inertia"])
    assert p.temperature == pytest.approx(0.6, abs=0.06)
    assert p.inertia == pytest.approx(0.8, abs=0.2)
    alone = fit(recs, FITS["fitted"])
    assert nll(recs, alone) > nll(recs, p)
    assert nll(recs, alone) < nll(recs, Law(0.2))


def test_fit_recovers_a_pooled_law_with_lapses():
    recs = _synthetic_records(0.1, 0.0, 4000, np.random.default_rng(2), width=0.15,
                              lapse=0.08)
    p = fit(recs, FITS["fitted-pooled"])
    assert p.pool_width == pytest.approx(0.15, abs=0.04)
    assert p.lapse == pytest.approx(0.08, abs=0.03)
    assert nll(recs, p) < nll(recs, fit(recs, FITS["fitted"]))


def test_the_best_explaining_gamma_is_the_generating_one():
    recs = _synthetic_records(0.3, 0.0, 600, np.random.default_rng(5))
    recs[0]["preset"] = "p"
    best = _best_gamma(recs, Law(0.3), ["p", "absent"])
    assert best == {"p": {"before": 0.3, "after": 0.3}}


def test_evidence_sums_the_weighted_log_ratios():
    rec = _synthetic_records(0.5, 0.0, 40, np.random.default_rng(1))[0]
    rec["lambda"] = list(np.linspace(0, 1, 40))
    ev = evidence(rec["ranks"][:15], rec["match"][:15], rec["lambda"][:15], rec["gammas"],
                  rec["gamma_opponent"], [0.3, 0.8], Law(0.3))
    assert ev[0.3] == (0.0, 0.0)
    lik = law_likelihood(np.array(rec["ranks"][:15]), np.array(rec["match"][:15]), Law(0.3))
    ratio = np.log(lik[:, 3]) - np.log(lik[:, 8])
    w = np.array(rec["lambda"][:15]) / 1.5  # kappa = 1 / run length
    assert ev[0.8][0] == pytest.approx(float(w @ ratio))
    assert ev[0.8][1] == pytest.approx(float(ratio.sum()))


def test_posterior_mean_from_the_log_ratios():
    assert posterior_mean({0.2: (0.0, 0.0), 0.8: (0.0, 0.0)}) == pytest.approx(0.5)
    m = posterior_mean({0.2: (0.0, 0.0), 0.8: (np.log(3), 0.0)})  # 0.2 three times likelier
    assert m == pytest.approx(0.75 * 0.2 + 0.25 * 0.8)


@pytest.mark.parametrize("searches", ["estimate", "candidates"])
def test_quick_run_replays_the_loops_own_posterior(searches, synthetic_dataset, tmp_path):
    out = tmp_path / "om"
    assert main(["experiment", "opponent-model", "--data-root", str(synthetic_dataset),
                 "--scenario", "SYN_Roundabout", "--split", "all", "--quick",
                 "--max-gap", "1.0", "--traffic", "none", "--searches", searches,
                 "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["settings"]["inference"]["searches"] == searches
    law = loop_law(doc["settings"])
    want = LAWS[searches]
    assert (law.temperature, law.pool_width, law.lapse) == (want.temperature, want.pool_width,
                                                            want.lapse) and not law.inertia
    recs = _records(doc["records"])
    assert len(recs) == 2 and doc["summary"]["observations"] == sum(
        len(r["actions"]) for r in recs)
    for r in recs:
        k = len(r["actions"])
        assert np.array(r["ranks"]).shape == (k, 11, 6) and len(r["second_search"]) == k
        np.testing.assert_allclose(replay(r, loop_law(doc["settings"])),
                                   r["loop_estimate"], atol=1e-5)
        assert np.array(r["own_ranks"]).shape == (k, 5, 6) and len(r["own_lambda"]) == k
        own = evidence(r["own_ranks"], r["match"][:k], r["own_lambda"], AGAINST,
                       r["gamma_opponent"], AGAINST, Law(0.3))
        assert set(own) == set(AGAINST) and own[r["gamma_opponent"]] == (0.0, 0.0)
    report = (out / "report.md").read_text()
    for name, law in doc["summary"]["laws"].items():
        for preset, best in law["best_gamma"].items():
            assert {best["before"], best["after"]} <= set(GAMMAS.tolist())
        assert f"| {name} | {law['temperature']:.3f} | {law['inertia']:.3f} | " \
               f"{law['pool_width']:.3f} | {law['lapse']:.4f} | {law['nll']:.4f} |" in report
    for bad in (["--duration", "0"], ["--lapse", "1"]):
        assert main(["experiment", "opponent-model", "--data-root", str(synthetic_dataset),
                     "--scenario", "SYN_Roundabout", *bad, "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()
