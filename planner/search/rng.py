"""The search's random numbers: splitmix64 on a one-word state the caller owns.

numba's ``np.random`` keeps a hidden per-thread state and costs about 12 ns a draw on
this machine; a draw here is a few integer operations on ``state [1] uint64``, and a
tree's generator is part of the tree, so two searches never share one (threads over
candidate searches stay deterministic per seed). splitmix64 (Steele, Lea & Flood 2014)
passes BigCrush; the draw is the top 53 bits as a double in [0, 1).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2^-53


@njit(cache=True, inline="always", _nrt=False)
def uniform(state):
    """The next draw in [0, 1) from ``state [1] uint64`` (advanced in place)."""
    s = state[0] + _GOLDEN
    state[0] = s
    z = (s ^ (s >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return (z >> _S11) * _TO_UNIT


@njit(cache=True, inline="always", _nrt=False)
def below(state, n):
    """A uniform integer in ``[0, n)``."""
    return int(uniform(state) * n)


def new_state(seed: int) -> np.ndarray:
    """A generator state for ``seed`` (any non-negative integer)."""
    mixed = (int(seed) * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019) % (1 << 64)
    return np.array([mixed], dtype=np.uint64)
