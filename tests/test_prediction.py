import numpy as np
import pytest

from data.errors import DataError
from data.prediction import Prediction


def _pred(k=3, t=30, dt=0.1):
    modes = np.cumsum(np.ones((k, t, 2)), axis=1) * np.arange(1, k + 1)[:, None, None]
    covs = np.broadcast_to(np.eye(2) * 0.25, (k, t, 2, 2)).copy()
    return Prediction(modes, np.full(k, 1 / k), covs, dt, 12.0, 7)


def test_valid_prediction():
    p = _pred()
    assert (p.k, p.steps, p.horizon_s) == (3, 30, pytest.approx(3.0))
    np.testing.assert_allclose(p.times[[0, -1]], [12.1, 15.0])
    assert p.agent_id == 7


@pytest.mark.parametrize("change, message", [
    (dict(modes=np.zeros((3, 30))), "modes must be"),
    (dict(probs=np.array([0.5, 0.5])), "probs must be"),
    (dict(probs=np.array([0.5, 0.5, 0.5])), "sum to 1"),
    (dict(probs=np.array([1.2, -0.1, -0.1])), ">= 0"),
    (dict(covs=np.zeros((3, 29, 2, 2))), "covs must be"),
    (dict(dt=0.0), "dt must be positive"),
])
def test_invalid_fields(change, message):
    p = _pred()
    fields = dict(modes=p.modes, probs=p.probs, covs=p.covs, dt=p.dt, t0=p.t0, agent_id=7)
    with pytest.raises(DataError, match=message):
        Prediction(**(fields | change))


def test_covariances_must_be_spd_and_finite():
    p = _pred()
    asym = p.covs.copy()
    asym[0, 0, 0, 1] = 0.1
    with pytest.raises(DataError, match="symmetric"):
        Prediction(p.modes, p.probs, asym, 0.1, 0, 1)
    neg = p.covs.copy()
    neg[1, 3] = [[1.0, 2.0], [2.0, 1.0]]
    with pytest.raises(DataError, match="positive definite"):
        Prediction(p.modes, p.probs, neg, 0.1, 0, 1)
    bad = p.modes.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(DataError, match="finite"):
        Prediction(bad, p.probs, p.covs, 0.1, 0, 1)


def test_resample_to_planner_grid():
    p = _pred()
    r = p.resample(0.5, 5)
    assert r.modes.shape == (3, 5, 2) and r.dt == 0.5 and r.t0 == p.t0
    np.testing.assert_allclose(r.modes[:, :, 0], p.modes[:, [4, 9, 14, 19, 24], 0])
    half = p.resample(0.15, 2)  # between recorded steps: linear
    np.testing.assert_allclose(half.modes[0, 0], 0.5 * (p.modes[0, 0] + p.modes[0, 1]))
    with pytest.raises(DataError):
        p.resample(0.5, 7)  # past the 3 s horizon
    with pytest.raises(DataError):
        p.resample(0.05, 5)  # before the first step


def test_noisy_ground_truth():
    rng = np.random.default_rng(0)
    gt = np.stack([np.arange(1, 2001) * 0.1, np.zeros(2000)], axis=1)
    p = Prediction.from_ground_truth(gt, 0.1, 0.0, 3, rng, k=6, sigma_m=0.4)
    assert p.modes.shape == (6, 2000, 2)
    noise = p.modes - gt[None]
    assert noise.std() == pytest.approx(0.4, rel=0.02)
    assert abs(noise.mean()) < 0.01
    np.testing.assert_allclose(p.covs[2, 5], np.eye(2) * 0.16)
    np.testing.assert_allclose(p.probs, 1 / 6)
    again = Prediction.from_ground_truth(gt, 0.1, 0.0, 3, np.random.default_rng(0))
    np.testing.assert_array_equal(again.modes, p.modes)
