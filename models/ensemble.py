"""Deep ensembles: M independently trained members combined into one K-mode mixture.

**How modes are matched and pooled.** Member m gives K Gaussian-sequence modes with
probabilities ``p_mk``. The modes of every member are matched one-to-one to K reference
trajectories by the assignment (over all K! permutations) minimising the summed
average displacement; the reference starts as member 0's modes and is replaced by the
matched means, and the matching repeated, ``refine`` times. Each group of M matched
modes (one per member) is then reduced to one Gaussian per step by moment matching of
the pooled mixture:

    p_k   = (1/M) sum_m p_mk
    mu_k  = sum_m p_mk mu_mk / sum_m p_mk
    Sig_k = sum_m p_mk [Sig_mk + (mu_mk - mu_k)(mu_mk - mu_k)^T] / sum_m p_mk

so ``Sig_k`` holds the members' own (aleatoric) covariances plus their spread
(epistemic). A single member passes through unchanged.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import permutations

import numpy as np


@lru_cache(maxsize=8)
def _permutations(k: int) -> np.ndarray:
    return np.array(list(permutations(range(k))))


def _assign(ref: np.ndarray, modes: np.ndarray, perms: np.ndarray) -> np.ndarray:
    """Best permutation ``[B, K]`` mapping reference slots to ``modes`` (``[B, K, T, 2]``)."""
    dist = np.linalg.norm(ref[:, :, None] - modes[:, None], axis=-1).mean(-1)  # [B, K, K]
    k = ref.shape[1]
    cost = dist[:, np.arange(k)[None, :], perms].sum(-1)  # [B, n_perms]
    return perms[np.argmin(cost, axis=1)]


def _gather(a: np.ndarray, perm: np.ndarray) -> np.ndarray:
    return np.take_along_axis(a, perm.reshape(perm.shape + (1,) * (a.ndim - 2)), axis=1)


def combine(modes: np.ndarray, probs: np.ndarray, covs: np.ndarray, refine: int = 2):
    """Combines members: ``modes [M, B, K, T, 2]``, ``probs [M, B, K]``,
    ``covs [M, B, K, T, 2, 2]`` -> ``([B, K, T, 2], [B, K], [B, K, T, 2, 2])``."""
    ref, p, aleatoric, epistemic = combine_parts(modes, probs, covs, refine)
    return ref, p, aleatoric + epistemic


def combine_parts(modes: np.ndarray, probs: np.ndarray, covs: np.ndarray, refine: int = 2):
    """As :func:`combine`, the covariance as its two parts: ``(modes, probs, aleatoric,
    epistemic)``, ``Sig_k = aleatoric + epistemic`` (a single member: epistemic 0)."""
    m, _, k = probs.shape
    if m == 1:
        return modes[0], probs[0], covs[0], np.zeros_like(covs[0])
    perms = _permutations(k)
    ref = modes[0]
    for _ in range(max(1, refine)):
        order = [_assign(ref, modes[j], perms) for j in range(m)]
        mm = np.stack([_gather(modes[j], order[j]) for j in range(m)])
        pp = np.stack([_gather(probs[j], order[j]) for j in range(m)])
        w = pp / np.maximum(pp.sum(0, keepdims=True), 1e-12)  # [M, B, K]
        ref = (w[..., None, None] * mm).sum(0)
    cc = np.stack([_gather(covs[j], order[j]) for j in range(m)])
    diff = mm - ref[None]
    spread = diff[..., :, None] * diff[..., None, :]
    ww = w[..., None, None, None]
    p = pp.mean(0)
    return ref, p / p.sum(-1, keepdims=True), (ww * cc).sum(0), (ww * spread).sum(0)
