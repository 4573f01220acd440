"""The compiled search of the M-agent game (:mod:`planner.game.group_game`): Algorithms 1-2 with
one layer per agent per step.

A node at depth ``d = t M + m`` has agent m to move in step t; agents ``0..m-1`` have
chosen their step-t actions (``last``), the state is still ``x_t``. Its expansion
(Algorithm 2) checks what agent m's action decides: its path end, its traffic, and its
boxes against every agent that has already moved in the step (so a pair is checked as
soon as both have chosen); the last mover's child applies the joint step. Roll-outs pick
every agent's action at random within the jerk limit, or, for a guided agent, within
its range mode (:mod:`planner.search.rollout`'s rule); an unsafe roll-out scores 0 for all.
Back-propagation adds each agent's reward (mean-courtesy, :func:`planner.game.group_game.
rewards`) times the node's ``w_conf`` (the summed probability of the ranges containing
the agent whose action reached it; 1 elsewhere).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..game.dynamics import advance
from .group_rollout import own_ok, pair_ok, range_pick, rollout_group
from .mcts import _kill, _untried_action, attach_child, select_child
from .rng import new_state
from .rollout import progress
from .tree import UNSAFE, UNTRIED


class GroupTree(NamedTuple):
    """Node arrays as :class:`planner.search.TreeArrays` with an agent axis ``M``:
    ``qs``/``eg``/``acc`` ``[C, M]``, ``oth [C, M]`` (summed mean egoism of the others of
    each agent, ``o_i``), ``sq [C, M, 3]`` (summed ``eg_i^2, o_i^2, eg_i o_i``, for
    standard errors), ``state [C, M, 2]``, ``last [C, M]``, ``mode [C, M]``,
    ``best_seq [C, M, N]``; scratch ``seq [M, N]``, ``s``/``v``/``acc_s`` ``[M]`` and
    ``lst``/``md``/``j`` ``[M]`` for the roll-out."""

    parent: np.ndarray
    depth: np.ndarray
    act: np.ndarray
    child: np.ndarray
    ntried: np.ndarray
    nlive: np.ndarray
    dead: np.ndarray
    visits: np.ndarray
    qs: np.ndarray
    eg: np.ndarray
    oth: np.ndarray
    sq: np.ndarray
    state: np.ndarray
    last: np.ndarray
    acc: np.ndarray
    mode: np.ndarray
    wconf: np.ndarray
    best_q: np.ndarray
    best_seq: np.ndarray
    count: np.ndarray
    rng: np.ndarray
    seq: np.ndarray
    s: np.ndarray
    v: np.ndarray
    acc_s: np.ndarray
    lst: np.ndarray
    md: np.ndarray
    j: np.ndarray


def make_group_tree(capacity: int, m: int, n_actions: int, horizon: int,
                    seed: int = 0) -> GroupTree:
    f8, i4 = np.float64, np.int32
    return GroupTree(
        np.full(capacity, -1, i4), np.zeros(capacity, i4), np.full(capacity, -1, i4),
        np.full((capacity, n_actions), UNTRIED, i4), np.zeros(capacity, i4),
        np.zeros(capacity, i4), np.zeros(capacity, np.bool_), np.zeros(capacity, i4),
        np.zeros((capacity, m), f8), np.zeros((capacity, m), f8),
        np.zeros((capacity, m), f8), np.zeros((capacity, m, 3), f8),
        np.zeros((capacity, m, 2), f8), np.full((capacity, m), -1, i4),
        np.zeros((capacity, m), f8), np.full((capacity, m), -1, i4), np.ones(capacity, f8),
        np.full(capacity, -1.0, f8), np.zeros((capacity, m, horizon), np.int8),
        np.zeros(2, np.int64), new_state(seed), np.zeros((m, horizon), np.int64),
        np.zeros(m, f8), np.zeros(m, f8), np.zeros(m, f8), np.zeros(m, np.int64),
        np.zeros(m, np.int64), np.zeros(m, np.int64))


@njit(cache=True, _nrt=False)
def _expand(T, node, g, guide, p):
    m_all = g.ds.shape[0]
    d = T.depth[node]
    t, m = d // m_all, d % m_all
    while T.ntried[node] < p.allowed_count[d]:
        j = _untried_action(T, node, p.allowed[m, t], p.actions.shape[0])
        T.ntried[node] += 1
        s, v, a = T.state[node, m, 0], T.state[node, m, 1], p.actions[j]
        ok = own_ok(g, m, t, p, s, v, a)
        for i in range(m):
            if not ok:
                break
            ok = pair_ok(g, i, m, p, T.state[node, i, 0], T.state[node, i, 1],
                         p.actions[T.last[node, i]], s, v, a)
        if not ok:
            T.child[node, j] = UNSAFE
            continue
        c = attach_child(T, node, j, d)
        for i in range(m_all):
            T.last[c, i], T.mode[c, i] = T.last[node, i], T.mode[node, i]
            T.state[c, i, 0], T.state[c, i, 1] = T.state[node, i, 0], T.state[node, i, 1]
            T.acc[c, i] = T.acc[node, i]
        T.last[c, m] = j
        if m == m_all - 1:  # the step is complete: everyone moves
            for i in range(m_all):
                ji = T.last[c, i]
                s1, v1 = advance(T.state[c, i, 0], T.state[c, i, 1], p.actions[ji], p.dt,
                                 g.vmax[i])
                T.state[c, i, 0], T.state[c, i, 1] = s1, v1
                # (acc + comfort) + progress: the pair kernel's summation order
                T.acc[c, i] = T.acc[c, i] + p.comfort[ji] + progress(v1, p)
        s1, v1 = advance(s, v, a, p.dt, g.vmax[m])
        w, mode = range_pick(t + 1, m, s1, v1, g, guide, p, T.rng)
        T.wconf[c] = w
        if mode >= 0:
            T.mode[c, m] = mode
        return c
    return -1


@njit(cache=True, _nrt=False)
def _others(eg, i):
    """The mean egoism of the agents other than i (summed one by one: at M = 2 exactly
    the other's)."""
    m_all = eg.shape[0]
    others = 0.0
    for j in range(m_all):
        if j != i:
            others += eg[j]
    return others / (m_all - 1)


@njit(cache=True, _nrt=False)
def _reward(g, eg, i):
    """Agent i's reward from the egoism ``eg [M]`` (at M = 2 exactly the pair kernel's
    ``gamma eg_i + (1 - gamma) eg_j``)."""
    return g.gamma[i] * eg[i] + (1.0 - g.gamma[i]) * _others(eg, i)


@njit(cache=True, _nrt=False)
def _backprop(T, leaf, safe, g, scale):
    m_all = g.ds.shape[0]
    for i in range(m_all):
        T.acc_s[i] = T.acc_s[i] / scale if safe else 0.0
    q0 = _reward(g, T.acc_s, 0)
    n = leaf
    while n >= 0:
        T.visits[n] += 1
        w = T.wconf[n]
        for i in range(m_all):
            e, o = T.acc_s[i], _others(T.acc_s, i)
            T.qs[n, i] += w * (g.gamma[i] * e + (1.0 - g.gamma[i]) * o)
            T.eg[n, i] += e
            T.oth[n, i] += o
            T.sq[n, i, 0] += e * e
            T.sq[n, i, 1] += o * o
            T.sq[n, i, 2] += e * o
        if safe and q0 > T.best_q[n]:
            T.best_q[n] = q0
            for i in range(m_all):
                for t in range(T.seq.shape[1]):
                    T.best_seq[n, i, t] = T.seq[i, t]
        n = T.parent[n]


@njit(cache=True, _nrt=False)
def run_group(n_iter, T, g, guide, p):
    """Runs ``n_iter`` more iterations; returns the total run on this tree."""
    m_all = g.ds.shape[0]
    terminal = m_all * p.horizon
    cap = T.parent.shape[0]
    for _ in range(n_iter):
        if T.dead[0] or T.count[0] >= cap:
            break
        T.count[1] += 1
        node = 0
        while True:  # selection and expansion
            if T.depth[node] == terminal:
                break
            if T.ntried[node] < p.allowed_count[T.depth[node]]:
                leaf = _expand(T, node, g, guide, p)
                if leaf >= 0:
                    node = leaf
                    break
            if T.nlive[node] == 0:
                _kill(T, node, p)
                break
            node = select_child(T, node, p.c_uct, T.depth[node] % m_all)
        n = node
        while T.parent[n] >= 0:  # the tree's actions into seq
            dd = T.depth[n] - 1
            T.seq[dd % m_all, dd // m_all] = T.act[n]
            n = T.parent[n]
        if T.dead[node]:
            safe = False
        elif T.depth[node] == terminal:
            safe = True
            for i in range(m_all):
                T.acc_s[i] = T.acc[node, i]
        else:
            safe = rollout_group(T, node, g, guide, p)
        _backprop(T, node, safe, g, p.reward_scale)
    return T.count[1]
