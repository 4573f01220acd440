import numpy as np
import pytest

from data import metrics as M


def test_min_ade_fde_pick_modes_independently():
    gt = np.zeros((1, 2, 2))
    modes = np.array([[[[1, 0], [1, 0]],      # ADE 1, FDE 1
                       [[0, 0], [3, 0]]]], float)  # ADE 1.5, FDE 3
    modes2 = np.array([[[[2, 0], [0.5, 0]], [[1, 0], [1, 0]]]], float)  # FDE 0.5 / ADE 1
    ade, fde, best = M.min_ade_fde(modes, gt)
    assert (ade[0], fde[0], best[0]) == (1.0, 1.0, 0)
    ade, fde, best = M.min_ade_fde(modes2, gt)
    assert (ade[0], fde[0], best[0]) == (1.0, 0.5, 1)


def test_miss_thresholds():
    np.testing.assert_allclose(M.miss_threshold([0.5, 1.4, 6.2, 11.0, 15.0]),
                               [1.0, 1.0, 1.5, 2.0, 2.0])


@pytest.mark.parametrize("err, speed, heading, missed", [
    ((0.9, 0.0), 0.5, 0.0, False),   # longitudinal 0.9 < 1
    ((1.1, 0.0), 0.5, 0.0, True),    # longitudinal 1.1 > 1
    ((1.4, 0.0), 6.2, 0.0, False),   # threshold 1.5 at 6.2 m/s
    ((1.6, 0.0), 6.2, 0.0, True),
    ((1.9, 0.0), 12.0, 0.0, False),  # threshold 2 above 11 m/s
    ((0.0, 1.1), 12.0, 0.0, True),   # lateral 1.1 > 1 at any speed
    ((0.0, 1.4), 6.2, np.pi / 2, False),  # heading north: that error is longitudinal
    ((1.1, 0.0), 6.2, np.pi / 2, True),   # ... and this one lateral
])
def test_misses_in_the_heading_frame(err, speed, heading, missed):
    gt = np.array([[10.0, 5.0]])
    final = gt[:, None] + np.array(err)[None, None]
    far = gt[:, None] + 10.0
    got = M.misses(np.concatenate([final, far], 1), gt, np.array([heading]), np.array([speed]))
    assert bool(got[0]) is missed


def test_coverage_counts_points_inside_the_ellipse():
    # Unit covariance: chi2(2) 0.9 quantile is 4.605 -> radius 2.146.
    gt = np.zeros((1, 4, 2))
    modes = np.array([[[[0.5, 0], [2.0, 0], [2.2, 0], [0, 3.0]]]])
    covs = np.broadcast_to(np.eye(2), (1, 1, 4, 2, 2))
    cov = M.coverage(modes, covs, gt, np.array([0]), levels=(0.5, 0.9))
    assert cov == {"0.5": 0.25, "0.9": 0.5}


def test_nll_of_a_single_gaussian():
    gt = np.zeros((1, 1, 2))
    modes = np.array([[[[1.0, 0.0]]]])
    covs = np.array([[[[[4.0, 0.0], [0.0, 1.0]]]]])
    expected = 0.5 * (1 / 4) + 0.5 * np.log(4.0) + np.log(2 * np.pi)
    assert M.mixture_nll(modes, np.ones((1, 1)), covs, gt)[0] == pytest.approx(expected)
    # A two-component mixture: log-sum-exp of the weighted likelihoods.
    modes2 = np.concatenate([modes, -modes], axis=1)
    covs2 = np.concatenate([covs, covs], axis=1)
    got = M.mixture_nll(modes2, np.array([[0.3, 0.7]]), covs2, gt)[0]
    assert got == pytest.approx(expected)  # symmetric: same likelihood either way


def test_constant_velocity():
    cv = M.constant_velocity(np.array([[1.0, 2.0]]), np.array([[10.0, 0.0]]), 3, 0.1)
    np.testing.assert_allclose(cv[0], [[2, 2], [3, 2], [4, 2]])
