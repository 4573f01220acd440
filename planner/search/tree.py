"""What the compiled search works on: the tree's node arrays and its two read-only inputs.

Three named tuples (numba compiles attribute access on them like plain variables):

* :class:`TreeArrays` — the struct-of-arrays tree, ``capacity`` nodes preallocated;
* :class:`SearchParams` — the search's scalar settings and action tables;
* :class:`GuideArrays` — the confidence ranges that guide it (empty: no heuristic).

The game itself is :class:`planner.game.GameArrays`. Node 0 is the root. A node at even
depth ``2t`` is an *ego node* (state ``x_t``, the ego to move), at odd depth ``2t + 1``
an *opponent node* (the ego's step-t action chosen, the state still ``x_t``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .rng import new_state

UNTRIED = -1  # child slot: action not tried yet
UNSAFE = -2  # child slot: action tried and found unsafe (never created)

RANGE_SV = 0  # confidence ranges in the guided agent's (s, v) along its path
RANGE_XY = 1  # confidence ranges in world position
RANGE_SPACE_CODES = {"sv": RANGE_SV, "xy": RANGE_XY}

EGO, OPPONENT = 0, 1


class TreeArrays(NamedTuple):
    """Node arrays (``C`` capacity, ``A`` actions, ``N`` horizon).

    ``parent [C]`` (-1 at the root), ``depth [C]``, ``act [C]`` (index of the action that
    led here), ``child [C, A]`` (node index, :data:`UNTRIED` or :data:`UNSAFE`),
    ``ntried [C]``, ``nlive [C]`` (live children), ``dead [C]``, ``visits [C]``, ``own
    [C]`` (iterations that ended here), ``qs [C, 2]`` (summed *searched* reward
    ``w_conf q`` of ego, opponent, which UCT reads), ``eg [C, 2]`` (summed egoism
    ``R_egoism / (N sum theta)`` of ego and opponent, 0 for an unsafe roll-out: each
    agent's reward is ``gamma eg_self + (1 - gamma) eg_other``), ``eg2 [C, 3]`` (summed
    squares ``eg_E^2, eg_O^2, eg_E eg_O``, for standard errors), ``state [C, 4]``
    (sE, vE, sO, vO), ``last [C, 2]`` (the agents' previous action indices, -1: none),
    ``acc [C, 2]`` (raw egoism summed along the path from the root), ``mode [C]`` (the
    range mode followed, -1: none), ``wconf [C]``, ``best_q [C]`` / ``best_seq [C, 2, N]``
    (the best safe roll-out through the node, by the ego's reward), ``count [2]`` (nodes
    used, iterations run), ``first [C, 3]`` (the egoism sums ``eg`` and the visits of the
    search's first half: split-half means expose how far a node's mean still drifts as
    the tree below it improves, which its per-roll-out variance does not), ``half [1]``
    (the iteration count at which that half ends; 0: no split), ``rng [1]`` (the tree's
    generator state, :mod:`planner.search.rng`), ``seq [2, N]`` (scratch: the current
    iteration's joint actions)."""

    parent: np.ndarray
    depth: np.ndarray
    act: np.ndarray
    child: np.ndarray
    ntried: np.ndarray
    nlive: np.ndarray
    dead: np.ndarray
    visits: np.ndarray
    own: np.ndarray
    qs: np.ndarray
    eg: np.ndarray
    eg2: np.ndarray
    state: np.ndarray
    last: np.ndarray
    acc: np.ndarray
    mode: np.ndarray
    wconf: np.ndarray
    best_q: np.ndarray
    best_seq: np.ndarray
    count: np.ndarray
    first: np.ndarray
    half: np.ndarray
    rng: np.ndarray
    seq: np.ndarray


def make_tree(capacity: int, n_actions: int, horizon: int, seed: int = 0) -> TreeArrays:
    """Preallocated node arrays for ``capacity`` nodes, the generator seeded with ``seed``."""
    f8, i4 = np.float64, np.int32
    return TreeArrays(
        parent=np.full(capacity, -1, i4), depth=np.zeros(capacity, i4),
        act=np.full(capacity, -1, i4), child=np.full((capacity, n_actions), UNTRIED, i4),
        ntried=np.zeros(capacity, i4), nlive=np.zeros(capacity, i4),
        dead=np.zeros(capacity, np.bool_), visits=np.zeros(capacity, i4),
        own=np.zeros(capacity, i4), qs=np.zeros((capacity, 2), f8),
        eg=np.zeros((capacity, 2), f8), eg2=np.zeros((capacity, 3), f8),
        state=np.zeros((capacity, 4), f8), last=np.full((capacity, 2), -1, i4),
        acc=np.zeros((capacity, 2), f8), mode=np.full(capacity, -1, i4),
        wconf=np.ones(capacity, f8), best_q=np.full(capacity, -1.0, f8),
        best_seq=np.zeros((capacity, 2, horizon), np.int8),
        count=np.zeros(2, np.int64), first=np.zeros((capacity, 3), f8),
        half=np.zeros(1, np.int64), rng=new_state(seed),
        seq=np.zeros((2, horizon), np.int8))


class SearchParams(NamedTuple):
    """Scalars: ``dt``, ``c_uct``, ``rho`` (range threshold), reward ``alpha``, ``beta``,
    ``theta_progress``, ``reward_scale`` (``N sum theta``), ``substeps``, ``horizon``.
    Tables: ``actions [A]`` (m/s^2), ``comfort [A]`` (``theta_comfort exp(-alpha a^2)``,
    the comfort feature of each action), ``allowed [2, N, A]`` (the actions each agent may
    take at each step), ``allowed_count [2N + 1]`` (per depth), roll-out candidates
    ``cand [2, N, A + 1, A]`` / ``ncand [2, N, A + 1]`` (per agent, step and previous
    action index + 1: the allowed actions within ``j_comf`` of it)."""

    dt: float
    c_uct: float
    rho: float
    alpha: float
    beta: float
    theta_progress: float
    reward_scale: float
    substeps: int
    horizon: int
    actions: np.ndarray
    comfort: np.ndarray
    allowed: np.ndarray
    allowed_count: np.ndarray
    cand: np.ndarray
    ncand: np.ndarray


class GuideArrays(NamedTuple):
    """Confidence ranges about agent ``agent`` (:data:`OPPONENT`, the paper's case, or
    :data:`EGO` for the opponent's own planner) in ``space`` (:data:`RANGE_SV` or
    :data:`RANGE_XY`): ``mean [K, N, 2]``, ``inv [K, N, 4]`` (flat inverse covariances),
    ``prob [K]``. ``K = 0``: no heuristic."""

    mean: np.ndarray
    inv: np.ndarray
    prob: np.ndarray
    agent: int
    space: int
