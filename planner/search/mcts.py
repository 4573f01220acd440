"""The compiled search loop (paper Algorithms 1 and 2) of the game of M agents over
:class:`planner.search.TreeArrays`.

One layer per agent per step (:mod:`planner.search.tree`): the last mover's action
completes the joint step and creates the node of step ``t + 1``; depth ``M N`` is
terminal. One iteration:

* **Selection**: UCT on the mover's searching reward, ``Q_s/C + c sqrt(2 ln C(parent) /
  C)``; rewards are in [0, 1].
* **Expansion**: a random untried action of the mover; an unsafe child is never created
  (:data:`~planner.search.tree.UNSAFE`) and the next untried action is tried (Algorithm
  2). What the mover's action decides is checked: its limit (its path end, or a stop
  line it owes a stop at, :func:`planner.game.safety.limit_after`), its traffic
  (:mod:`planner.game.traffic`) and its boxes against every agent that has already
  moved in the step (:func:`planner.game.safety.step_clear`), so a pair is checked as
  soon as both have chosen. A node all of whose actions are unsafe is *dead*; dead
  nodes are skipped by selection, and a parent whose children are all dead dies too. A dead root
  means no safe plan exists.
* **Roll-out** to the horizon (:func:`planner.search.rollout.rollout`).
* **Back-propagation** of every agent's egoism (and their products) and of ``q_s = w_conf
  q_i``, where ``w_conf`` is the sum of the p_i of the ranges containing the agent whose
  action reached the node (1 elsewhere, and for an unguided agent). Every node keeps the
  best safe roll-out (by agent 0's reward) that passed through it, for completing a plan
  below the deepest node.

:func:`run` runs ``n_iter`` more iterations on a tree that may already hold earlier ones
(so a wall-time budget can call it in chunks).

**Compilation.** The functions an iteration calls once (descent, expansion, roll-out,
back-propagation) are inlined into :func:`run` at numba's level (``inline="always"``):
a compiled call passes every array of the named tuples it takes (the tree, the scratch,
the game, the guide) as separate words on the stack, which cost more than the work of
several of them. UCT reads its terms per visit count from a table
(:func:`planner.search.tree.uct_table`), the values it would compute in line.
"""

from __future__ import annotations

import math

from numba import njit

from ..game.dynamics import advance
from ..game.safety import limit_after, move_clear
from .rng import below
from .rollout import agent_reward, progress, range_pick, rollout
from .tree import UNSAFE, UNTRIED


@njit(cache=True, inline="always", _nrt=False)
def _path_actions(T, W, node, p):
    """Writes the actions from the root to ``node`` into ``W.seq [M, N]``."""
    n = node
    while T.parent[n] >= 0:
        d = T.depth[n] - 1
        W.seq[d % len(p.agents), d // len(p.agents)] = T.act[n]
        n = T.parent[n]


@njit(cache=True, _nrt=False)
def _kill(T, node, p):
    """Marks ``node`` dead and propagates to ancestors left with no live child."""
    n = node
    while n >= 0:
        T.dead[n] = True
        parent = T.parent[n]
        if parent < 0:
            return
        T.nlive[parent] -= 1
        if T.nlive[parent] > 0 or T.ntried[parent] < p.allowed_count[T.depth[parent]]:
            return
        n = parent


@njit(cache=True, _nrt=False)
def _untried_action(T, node, row, n_actions):
    """A uniformly random allowed action of ``node`` not tried yet."""
    k = 0
    for j in range(n_actions):
        if row[j] and T.child[node, j] == UNTRIED:
            k += 1
    r = below(T.rng, k)
    for j in range(n_actions):
        if row[j] and T.child[node, j] == UNTRIED:
            if r == 0:
                return j
            r -= 1
    return -1


@njit(cache=True, inline="always", _nrt=False)
def _safe_move(T, W, node, m, t, j, g, p):
    """Whether mover ``m``'s action ``j`` at ``node`` (step ``t``) is safe given the
    step-t actions of the agents before it (scratch rows filled for ``0..m``)."""
    for i in range(m + 1):
        W.s[i], W.v[i] = T.state[node, i, 0], T.state[node, i, 1]
        W.a[i] = p.actions[T.last[node, i] if i < m else j]
        W.s1[i], W.v1[i] = advance(W.s[i], W.v[i], W.a[i], p.dt, g.vmax[i])
    return move_clear(g, t, m, (W.s, W.v, W.a, W.s1), W.v1[m], T.limit[node, m], p.dt,
                      p.substeps)


@njit(cache=True, inline="always", _nrt=False)
def _attach(T, W, node, j, d, m, g, p):
    """Allocates ``node``'s child by mover ``m``'s action ``j`` (``node`` at depth ``d``,
    the scratch rows as :func:`_safe_move` left them); the last mover's child holds the
    next step's state, limits and egoism."""
    m_all = len(p.agents)
    c = T.count[0]
    T.count[0] += 1
    T.child[node, j] = c
    T.nlive[node] += 1
    T.parent[c], T.depth[c], T.act[c] = node, d + 1, j
    T.wconf[c] = 1.0
    for i in range(m_all):
        T.last[c, i], T.mode[c, i] = T.last[node, i], T.mode[node, i]
        T.state[c, i, 0], T.state[c, i, 1] = T.state[node, i, 0], T.state[node, i, 1]
        T.limit[c, i] = T.limit[node, i]
        T.acc[c, i] = T.acc[node, i]
    T.last[c, m] = j
    if m == m_all - 1:  # the step is complete: everyone moves
        t = d // m_all
        for i in range(m_all):
            T.state[c, i, 0], T.state[c, i, 1] = W.s1[i], W.v1[i]
            T.limit[c, i] = limit_after(g, i, T.limit[c, i], W.s1[i], W.v1[i])
            # (acc + comfort) + progress: the summation order of every reported result
            T.acc[c, i] = T.acc[c, i] + p.comfort[T.last[c, i]] + progress(W.v1[i], t, p)
    return c


@njit(cache=True, inline="always", _nrt=False)
def _expand(T, W, node, g, guide, p):
    """Tries untried actions of ``node``'s mover until one is safe; returns the child or
    -1."""
    m_all = len(p.agents)
    d = T.depth[node]
    t, m = d // m_all, d % m_all
    row = p.allowed[m, t]
    while T.ntried[node] < p.allowed_count[d]:
        j = _untried_action(T, node, row, p.actions.shape[0])
        T.ntried[node] += 1
        if not _safe_move(T, W, node, m, t, j, g, p):
            T.child[node, j] = UNSAFE
            continue
        c = _attach(T, W, node, j, d, m, g, p)
        if guide.guided[m]:
            w, mode = range_pick(t + 1, m, W.s1[m], W.v1[m], g, guide, p, T.rng)
            T.wconf[c] = w
            if mode >= 0:
                T.mode[c, m] = mode
        return c
    return -1


@njit(cache=True, _nrt=False)
def select_child(T, node, c_uct, uct):
    """UCT among ``node``'s live children on its mover's searching reward (a child's
    ``dead`` flag is read only when it would win; ``uct``:
    :func:`planner.search.tree.uct_table`, the same values as computed in line)."""
    best, pick = -1e300, -1
    rows = uct.shape[0]
    n = max(T.visits[node], 1)
    explore = c_uct * (uct[n, 0] if n < rows else math.sqrt(2.0 * math.log(n)))
    for j in range(T.child.shape[1]):
        c = T.child[node, j]
        if c < 0:
            continue
        n = T.visits[c]
        if n < rows:
            u = T.qs[c] * uct[n, 1] + explore * uct[n, 2]
        else:
            inv = 1.0 / n
            u = T.qs[c] * inv + explore * math.sqrt(inv)
        if u > best and not T.dead[c]:
            best, pick = u, c
    return pick


@njit(cache=True, inline="always", _nrt=False)
def _leaf_values(W, safe, gamma, p):
    """The iteration's normalised egoism ``W.e`` (0 when unsafe), every agent's reward
    ``W.q`` (the others' egoism summed one by one: at M = 2 exactly the other's) and the
    products ``W.pr``."""
    m_all = len(p.agents)
    for i in range(m_all):
        W.e[i] = W.e[i] / p.reward_scale if safe else 0.0
    for i in range(m_all):
        W.q[i] = agent_reward(gamma, W.e, i, m_all)
    for i in range(m_all):  # moment_index's order: the squares, then i < j
        W.pr[i] = W.e[i] * W.e[i]
    k = m_all
    for i in range(m_all):
        for j in range(i + 1, m_all):
            W.pr[k] = W.e[i] * W.e[j]
            k += 1


@njit(cache=True, inline="always", _nrt=False)
def _backprop(T, W, leaf, safe, g, p):
    _leaf_values(W, safe, g.gamma, p)
    m_all = len(p.agents)
    n_pr = m_all * (m_all + 1) // 2
    first_half = T.count[1] <= T.half[0]
    q, e, pr = W.q, W.e, W.pr
    q0 = q[0]
    T.own[leaf] += 1
    n, d = leaf, T.depth[leaf]
    while n >= 0:
        T.visits[n] += 1
        parent = T.parent[n]
        d -= 1  # the parent's depth; its mover is d % M
        if parent >= 0:  # w_conf: 1 except at the nodes a guided agent's actions reach
            T.qs[n] += T.wconf[n] * q[d % m_all]
        for i in range(m_all):
            T.eg[n, i] += e[i]
        for k in range(n_pr):
            T.eg2[n, k] += pr[k]
        if first_half:
            for i in range(m_all):
                T.first[n, i] += e[i]
            T.first[n, m_all] += 1.0
        if safe and q0 > T.best_q[n]:
            T.best_q[n] = q0
            for i in range(m_all):
                for t in range(p.horizon):
                    T.best_seq[n, i, t] = W.seq[i, t]
        n = parent


@njit(cache=True, inline="always", _nrt=False)
def _descend(T, W, g, guide, p, terminal):
    """Selection and expansion from the root: the leaf where this iteration's roll-out
    starts (a dead node if the descent ran into one)."""
    node = 0
    while True:
        if T.depth[node] == terminal:
            return node
        if T.ntried[node] < p.allowed_count[T.depth[node]]:
            leaf = _expand(T, W, node, g, guide, p)
            if leaf >= 0:
                return leaf
        if T.nlive[node] == 0:
            _kill(T, node, p)
            return node
        node = select_child(T, node, p.c_uct, p.uct)


@njit(cache=True, _nrt=False)
def run(n_iter, T, W, g, guide, p):
    """Runs ``n_iter`` more iterations with the tree's own generator ``T.rng`` (``W``:
    :class:`planner.search.tree.Work`); returns the total iterations run on this tree."""
    m_all = len(p.agents)
    terminal = m_all * p.horizon
    cap = T.parent.shape[0]
    for _ in range(n_iter):
        if T.dead[0] or T.count[0] >= cap:
            break
        T.count[1] += 1
        leaf = _descend(T, W, g, guide, p, terminal)
        _path_actions(T, W, leaf, p)
        if T.dead[leaf]:
            safe = False
        elif T.depth[leaf] == terminal:
            safe = True
            for i in range(m_all):
                W.e[i] = T.acc[leaf, i]
        else:
            safe = rollout(T, W, leaf, g, guide, p)
        _backprop(T, W, leaf, safe, g, p)
    return T.count[1]
