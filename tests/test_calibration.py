"""The ensemble's covariance calibration, the reflection augmentation and the lane
encoders (issue 17)."""

import numpy as np
import pytest
import torch

from models.calibration import CovCalibration, fit, fit_scales
from models.ensemble import combine_parts
from models.net import NetConfig, TrajectoryNet
from training.augment import reflect


def _gauss(rng, n, f, scale):
    """Points drawn with covariance ``scale**2 * I`` per step ``[n, f, 2]``."""
    return rng.normal(0, 1, (n, f, 2)) * np.asarray(scale)[None, :, None]


def test_fit_scales_makes_each_step_cover_exactly():
    rng = np.random.default_rng(0)
    f = 5
    diff = _gauss(rng, 4000, f, np.linspace(1, 3, f))  # true sigma grows with the step
    eye = np.broadcast_to(np.eye(2), (4000, f, 2, 2))
    s = fit_scales(diff, eye, np.zeros_like(eye), 0.9)
    np.testing.assert_allclose(np.sqrt(s), np.linspace(1, 3, f), rtol=0.06)
    m2 = (diff ** 2).sum(-1) / s
    np.testing.assert_allclose(np.mean(m2 <= -2 * np.log(0.1), 0), 0.9, atol=0.002)


def test_the_epistemic_part_is_kept_and_narrows_the_scale():
    rng = np.random.default_rng(1)
    diff = _gauss(rng, 4000, 2, [2.0, 2.0])  # total variance 4
    eye = np.broadcast_to(np.eye(2), (4000, 2, 2, 2))
    alone = fit_scales(diff, eye, np.zeros_like(eye), 0.9)
    shared = fit_scales(diff, eye, 3.0 * eye, 0.9)  # spread 3 explains most of it
    np.testing.assert_allclose(alone, 4.0, rtol=0.1)
    np.testing.assert_allclose(shared, 1.0, rtol=0.3)
    cal = CovCalibration((1.0,), np.stack([shared, shared]), 0.9)
    out = cal.apply(eye[:, None], 3.0 * eye[:, None], np.full(4000, 5.0))
    np.testing.assert_allclose(out[0, 0, 0], (shared[0] + 3.0) * np.eye(2))


def test_bands_fit_apart_and_thin_bands_pool():
    rng = np.random.default_rng(2)
    slow, fast = _gauss(rng, 3000, 3, [0.5] * 3), _gauss(rng, 3000, 3, [2.0] * 3)
    diff = np.concatenate([slow, fast, _gauss(rng, 50, 3, [9.0] * 3)])
    speed = np.concatenate([np.full(3000, 0.5), np.full(3000, 6.0), np.full(50, 12.0)])
    eye = np.broadcast_to(np.eye(2), (len(diff), 3, 2, 2))
    cal = fit(diff, eye, np.zeros_like(eye), speed, edges=(1.0, 4.0, 8.0))
    s = np.asarray(cal.scales)
    assert s.shape == (4, 3)
    np.testing.assert_allclose(np.sqrt(s[0]), 0.5, rtol=0.08)
    np.testing.assert_allclose(np.sqrt(s[2]), 2.0, rtol=0.08)
    np.testing.assert_allclose(s[1], s[3])  # empty and thin bands: the pooled factor
    again = CovCalibration.from_meta(cal.to_meta())
    np.testing.assert_allclose(again.factors(np.array([0.2, 6.0])), s[[0, 2]])
    with pytest.raises(ValueError):
        CovCalibration((1.0,), np.ones((3, 2)), 0.9)


def test_combine_parts_add_up_to_the_moment_match():
    modes = np.zeros((2, 1, 1, 1, 2))
    modes[0, ..., 0], modes[1, ..., 0] = -1.0, 1.0
    covs = np.broadcast_to(np.eye(2) * 0.5, (2, 1, 1, 1, 2, 2))
    _, _, a, e = combine_parts(modes, np.ones((2, 1, 1)), covs)
    np.testing.assert_allclose(a[0, 0, 0], 0.5 * np.eye(2))
    np.testing.assert_allclose(e[0, 0, 0], [[1.0, 0.0], [0.0, 0.0]])


def _frame_inputs(b=6):
    g = torch.Generator().manual_seed(0)
    return ({"hist": torch.randn(b, 10, 5, generator=g),
             "nbr": torch.randn(b, 8, 10, 5, generator=g),
             "nbr_ok": torch.ones(b, 8, dtype=torch.bool),
             "lane": torch.randn(b, 16, 10, 5, generator=g),
             "lane_ok": torch.ones(b, 16, dtype=torch.bool)},
            torch.randn(b, 30, 2, generator=g))


def test_reflection_mirrors_the_chosen_samples_whole():
    x, fut = _frame_inputs()
    y, g = reflect(x, fut, 1.0, torch.Generator().manual_seed(0))
    for k in ("hist", "nbr", "lane"):
        np.testing.assert_array_equal(y[k][..., [0, 2, 4]], x[k][..., [0, 2, 4]])
        np.testing.assert_array_equal(y[k][..., [1, 3]], -x[k][..., [1, 3]])
    np.testing.assert_array_equal(g[..., 1], -fut[..., 1])
    same, f0 = reflect(x, fut, 0.0, torch.Generator())
    assert same is x and f0 is fut
    x, fut = _frame_inputs(200)
    half, _ = reflect(x, fut, 0.5, torch.Generator().manual_seed(3))
    flipped = (half["hist"][:, :, 1] == -x["hist"][:, :, 1]).all(-1)
    kept = (half["hist"][:, :, 1] == x["hist"][:, :, 1]).all(-1)
    assert bool((flipped | kept).all()) and 70 < int(flipped.sum()) < 130


@pytest.mark.parametrize("encoder", ["flat", "pointnet"])
def test_lane_encoders_and_the_map_switch(encoder):
    x, _ = _frame_inputs()
    torch.manual_seed(0)
    net = TrajectoryNet(NetConfig(hidden=16, lane_encoder=encoder))
    mu, sigma, rho, logits = net(x)
    assert mu.shape == (6, 6, 30, 2) and logits.shape == (6, 6)
    torch.manual_seed(0)
    blind = TrajectoryNet(NetConfig(hidden=16, lane_encoder=encoder, use_map=False))
    other = dict(x, lane=torch.randn_like(x["lane"]))
    np.testing.assert_allclose(blind(x)[0].detach(), blind(other)[0].detach(), atol=1e-5)
    assert not torch.allclose(net(x)[0], net(other)[0])


def test_old_checkpoint_configs_read_as_pointnet():
    doc = NetConfig().to_dict()
    del doc["lane_encoder"], doc["use_map"]
    cfg = NetConfig.from_dict(doc)
    assert cfg.lane_encoder == "pointnet" and cfg.use_map
    with pytest.raises(ValueError):
        NetConfig(lane_encoder="graph")


def test_the_cli_spells_the_lane_encoders_as_the_network_does():
    from models.net import LANE_ENCODERS
    from phmcts.wiring.vocabulary import LANE_ENCODERS as CLI
    assert CLI == LANE_ENCODERS
