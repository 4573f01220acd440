"""What the compiled search works on: the tree's node arrays and its two read-only inputs.

Three named tuples (numba compiles attribute access on them like plain variables):

* :class:`TreeArrays` — the struct-of-arrays tree of the game of M agents, ``capacity``
  nodes preallocated;
* :class:`SearchParams` — the search's scalar settings and action tables;
* :class:`GuideArrays` — the confidence ranges that guide it, per agent.

The game itself is :class:`planner.game.GameArrays`. Node 0 is the root. A node at depth
``d = t M + m`` has agent ``m`` to move in step ``t``: agents ``0..m-1`` have chosen their
step-t actions (``last``), the state is still ``x_t``; depth ``M N`` is terminal. At M = 2
(the paper's game) even depths are ego nodes, odd depths opponent nodes.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numba import njit

from .rng import new_state

UNTRIED = -1  # child slot: action not tried yet
UNSAFE = -2  # child slot: action tried and found unsafe (never created)

RANGE_SV = 0  # confidence ranges in the guided agent's (s, v) along its path
RANGE_XY = 1  # confidence ranges in world position
RANGE_SPACE_CODES = {"sv": RANGE_SV, "xy": RANGE_XY}



def moment_index(m: int) -> list[tuple[int, int]]:
    """The agent pairs ``(i, j)`` of :attr:`TreeArrays.eg2`'s columns: the squares ``(i,
    i)`` first, then the products ``i < j`` in order (at M = 2: E^2, O^2, E O)."""
    return [(i, i) for i in range(m)] + [(i, j) for i in range(m) for j in range(i + 1, m)]


class TreeArrays(NamedTuple):
    """Node arrays (``C`` capacity, ``M`` agents, ``A`` actions, ``N`` horizon, ``P = M (M
    + 1) / 2``).

    ``parent [C]`` (-1 at the root), ``depth [C]``, ``act [C]`` (index of the action
    that led here), ``child [C, A]`` (node index, :data:`UNTRIED` or :data:`UNSAFE`),
    ``ntried [C]``, ``nlive [C]`` (live children), ``dead [C]``, ``visits [C]``, ``own
    [C]`` (iterations that ended here), ``qs [C]`` (the summed *searched* reward
    ``w_conf q_i`` of the agent i whose action led to the node, which UCT reads), ``eg
    [C, M]`` (summed normalised egoism ``R_egoism / reward_scale``, 0 for an unsafe
    roll-out: each agent's reward is a gamma mix of them, :func:`planner.game.rewards`),
    ``eg2 [C, P]`` (summed products ``eg_i eg_j`` in :func:`moment_index`'s order, for
    standard errors), ``state [C, M, 2]`` (s, v), ``limit [C, M]`` (the arc length each
    agent may not pass from there: its owed stop point, else its path end), ``last [C,
    M]`` (the agents' latest action indices, -1: none), ``acc [C, M]`` (raw egoism
    summed along the path from the root), ``mode [C, M]`` (the range mode each guided
    agent follows, -1: none), ``wconf [C]``, ``best_q [C]`` / ``best_seq [C, M, N]``
    (the best safe roll-out through the node, by agent 0's reward), ``count [2]`` (nodes
    used, iterations run), ``first [C, M + 1]`` (the egoism sums and the visits of the
    search's first half: split-half means expose how far a node's mean still drifts as
    the tree below it improves, which its per-roll-out variance does not), ``half [1]``
    (the iteration at which that half ends; 0: no split), ``rng [1]`` (the tree's
    generator state, :mod:`planner.search.rng`)."""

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
    limit: np.ndarray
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

    @property
    def m(self) -> int:
        return self.eg.shape[1]


def make_tree(capacity: int, m: int, n_actions: int, horizon: int,
              seed: int = 0) -> TreeArrays:
    """Preallocated node arrays for ``capacity`` nodes of an ``m``-agent game, the
    generator seeded with ``seed``."""
    f8, i4, i8 = np.float64, np.int32, np.int64
    pairs = moment_index(m)
    return TreeArrays(
        parent=np.full(capacity, -1, i4), depth=np.zeros(capacity, i4),
        act=np.full(capacity, -1, i4), child=np.full((capacity, n_actions), UNTRIED, i4),
        ntried=np.zeros(capacity, i4), nlive=np.zeros(capacity, i4),
        dead=np.zeros(capacity, np.bool_), visits=np.zeros(capacity, i4),
        own=np.zeros(capacity, i4), qs=np.zeros(capacity, f8),
        eg=np.zeros((capacity, m), f8), eg2=np.zeros((capacity, len(pairs)), f8),
        state=np.zeros((capacity, m, 2), f8),
        limit=np.zeros((capacity, m), f8), last=np.full((capacity, m), -1, i4),
        acc=np.zeros((capacity, m), f8), mode=np.full((capacity, m), -1, i4),
        wconf=np.ones(capacity, f8), best_q=np.full(capacity, -1.0, f8),
        best_seq=np.zeros((capacity, m, horizon), np.int8),
        count=np.zeros(2, i8), first=np.zeros((capacity, m + 1), f8),
        half=np.zeros(1, i8), rng=new_state(seed))


class Work(NamedTuple):
    """One iteration's scratch, apart from the tree so that the kernels' calls that do
    not need it do not carry it: ``seq [M, N]`` (the iteration's joint actions), ``[M]``
    rows ``s``, ``v`` (a step's start), ``s1``, ``v1`` (its end), ``a``
    (accelerations), ``lim`` (limits), ``lst`` (latest actions), ``md`` (modes), ``j`` (action indices),
    ``e`` (egoism), ``q`` (rewards); ``pr [P]`` (the products of ``e`` in
    :func:`moment_index`'s order)."""

    seq: np.ndarray
    s: np.ndarray
    v: np.ndarray
    s1: np.ndarray
    v1: np.ndarray
    a: np.ndarray
    lim: np.ndarray
    lst: np.ndarray
    md: np.ndarray
    j: np.ndarray
    e: np.ndarray
    q: np.ndarray
    pr: np.ndarray


def make_work(m: int, horizon: int) -> Work:
    """The scratch of an ``m``-agent search."""
    f8, i8 = np.float64, np.int64
    return Work(np.zeros((m, horizon), np.int8), *(np.zeros(m, f8) for _ in range(6)),
                *(np.zeros(m, i8) for _ in range(3)), np.zeros(m, f8), np.zeros(m, f8),
                np.zeros(len(moment_index(m)), f8))


UCT_ROWS = 1 << 16  # visit counts the UCT table holds (beyond: computed in line)


@njit(cache=True, _nrt=False)
def _fill_uct(tab):
    for n in range(1, tab.shape[0]):
        tab[n, 0] = math.sqrt(2.0 * math.log(n))
        inv = 1.0 / n
        tab[n, 1], tab[n, 2] = inv, math.sqrt(inv)


@lru_cache(maxsize=1)
def uct_table() -> np.ndarray:
    """``[U, 3]`` the terms of UCT per visit count ``n`` (:data:`UCT_ROWS` rows): ``sqrt(2
    ln n)``, ``1 / n`` and ``sqrt(1 / n)``, computed exactly as in line (row 0 is zeros and
    never read: the exploration term reads ``max(n, 1)``, and a child has been visited
    once at least), so that selection reads two loads a child instead of a division and
    a square root. One read-only table per process."""
    tab = np.zeros((UCT_ROWS, 3))
    _fill_uct(tab)
    tab.flags.writeable = False
    return tab


class SearchParams(NamedTuple):
    """Scalars: ``dt``, ``c_uct``, ``rho`` (range threshold), reward ``alpha``, ``beta``,
    ``reward_scale`` (``N sum theta + K theta_p``), ``substeps``, ``horizon``.
    Tables: ``actions [A]`` (m/s^2), ``comfort [A]`` (``theta_comfort exp(-alpha a^2)``,
    the comfort feature of each action), ``progress_w [N]`` (the progress feature's
    weight per step: :meth:`planner.game.config.RewardConfig.progress_weights`), ``allowed [M, N, A]`` (the actions each agent may
    take at each step), ``allowed_count [M N + 1]`` (per depth), roll-out candidates
    ``cand [M, N, A + 1, A]`` / ``ncand [M, N, A + 1]`` (per agent, step and previous
    action index + 1: the allowed actions within ``j_comf`` of it), ``uct [U, 3]``
    (:func:`uct_table`); ``agents``: ``(0, ..., M - 1)``, a tuple
    so that numba compiles the kernels once per M with ``M = len(agents)`` a constant (the
    loops over the agents unrolled, ``d // M`` and ``d % M`` without a division: measured
    1.5 x on the tree's bookkeeping at M = 2 against M read from an array's shape)."""

    dt: float
    c_uct: float
    rho: float
    alpha: float
    beta: float
    reward_scale: float
    substeps: int
    horizon: int
    actions: np.ndarray
    comfort: np.ndarray
    progress_w: np.ndarray
    allowed: np.ndarray
    allowed_count: np.ndarray
    cand: np.ndarray
    ncand: np.ndarray
    uct: np.ndarray
    agents: tuple


class GuideArrays(NamedTuple):
    """Confidence ranges about every guided agent (the paper's case: the opponent; the
    ego for the opponent's own planner; every predicted agent in a game of M), in
    ``space`` (:data:`RANGE_SV` or :data:`RANGE_XY`): ``mean [M, K, N, 2]``, ``inv [M, K,
    N, 4]`` (flat inverse covariances), ``prob [M, K]`` (0 for padding), ``guided [M]``."""

    mean: np.ndarray
    inv: np.ndarray
    prob: np.ndarray
    guided: np.ndarray
    space: int
