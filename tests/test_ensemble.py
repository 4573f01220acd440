import numpy as np
import pytest

from models.ensemble import combine


def _member(rng, b=3, k=3, t=4):
    modes = rng.normal(0, 5, (b, k, t, 2))
    probs = rng.dirichlet(np.ones(k), b)
    a = rng.normal(0, 1, (b, k, t, 2, 2))
    covs = a @ np.swapaxes(a, -1, -2) + np.eye(2) * 0.1
    return modes, probs, covs


def test_identical_members_in_any_mode_order_combine_to_themselves():
    rng = np.random.default_rng(0)
    modes, probs, covs = _member(rng)
    perm = [2, 0, 1]
    stacked = (np.stack([modes, modes[:, perm]]), np.stack([probs, probs[:, perm]]),
               np.stack([covs, covs[:, perm]]))
    m, p, c = combine(*stacked)
    np.testing.assert_allclose(m, modes, atol=1e-12)
    np.testing.assert_allclose(p, probs, atol=1e-12)
    np.testing.assert_allclose(c, covs, atol=1e-12)


def test_moment_matching_adds_the_members_spread():
    modes = np.zeros((2, 1, 1, 1, 2))
    modes[0, ..., 0], modes[1, ..., 0] = -1.0, 1.0
    probs = np.ones((2, 1, 1))
    covs = np.broadcast_to(np.eye(2) * 0.5, (2, 1, 1, 1, 2, 2))
    m, p, c = combine(modes, probs, covs)
    np.testing.assert_allclose(m[0, 0, 0], [0.0, 0.0])
    np.testing.assert_allclose(c[0, 0, 0], [[1.5, 0.0], [0.0, 0.5]])  # 0.5 + spread 1
    assert p[0, 0] == pytest.approx(1.0)


def test_output_is_a_valid_mixture():
    rng = np.random.default_rng(1)
    parts = [_member(rng) for _ in range(4)]
    m, p, c = combine(*(np.stack([x[i] for x in parts]) for i in range(3)))
    assert m.shape == (3, 3, 4, 2) and c.shape == (3, 3, 4, 2, 2)
    np.testing.assert_allclose(p.sum(-1), 1.0)
    assert np.all(np.linalg.eigvalsh(c) > 0)


def test_the_fast_forward_is_the_network_it_stands_for():
    """``models.net``'s forward computes what the plain layers would, up to rounding: one
    query's attention (``attend_one``) against ``nn.MultiheadAttention`` with padded
    tokens, and the decoder's first layer split by linearity against ``decode(h + q)``,
    with random biases so that no term can vanish."""
    import torch
    from torch import nn

    from models.net import NetConfig, TrajectoryNet, attend_one
    torch.manual_seed(0)
    attn = nn.MultiheadAttention(96, 4, batch_first=True)
    with torch.no_grad():
        attn.in_proj_bias.normal_()
        attn.out_proj.bias.normal_()
    q, tokens = torch.randn(32, 96), torch.randn(32, 25, 96)
    ok = torch.rand(32, 25) > 0.5
    ok[:, 0] = True
    want = attn(q[:, None], tokens, tokens, key_padding_mask=~ok)[0][:, 0]
    got = attend_one(attn, q, tokens, ok)
    assert torch.allclose(got, want, atol=1e-5) and want.abs().max() > 1
    tokens2 = tokens.clone()
    tokens2[~ok] = 1e3  # a padded token changes nothing
    assert torch.allclose(attend_one(attn, q, tokens2, ok), got, atol=1e-5)
    net = TrajectoryNet(NetConfig()).eval()
    h = torch.randn(7, 96)
    assert torch.allclose(net._decode(h), net.decode(h[:, None] + net.queries[None]),
                          atol=1e-5)
