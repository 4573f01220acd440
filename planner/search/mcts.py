"""The compiled search loop (paper Algorithms 1 and 2) over :class:`planner.search.TreeArrays`.

Layers alternate (see :mod:`planner.search.tree`): an opponent action completes the joint step
and creates the ego node at depth ``2t + 2`` with state ``x_{t+1}``; depth ``2N`` is
terminal. One iteration:

* **Selection**: UCT on the mover's searching reward, ``Q_s/C + c sqrt(2 ln C(parent) /
  C)`` (``Q_s^E`` below ego nodes, ``Q_s^O`` below opponent nodes); rewards are in [0, 1].
* **Expansion**: a random untried action of the mover; an unsafe child (ego leaving its
  path or meeting traffic; for opponent actions, a collision at any sub-step, either
  vehicle leaving its path or the opponent meeting traffic, :mod:`planner.game.traffic`) is
  never created (:data:`~planner.search.tree.UNSAFE`) and the next untried action is
  tried (Algorithm 2). A node all of whose actions are unsafe is *dead*; dead nodes are
  skipped by selection, and a parent whose children are all dead dies too. A dead root
  means no safe plan exists.
* **Roll-out** to the horizon (:func:`planner.search.rollout.rollout`).
* **Back-propagation** of both agents' egoism (and its squares) and of ``q_s = w_conf
  q``, where ``w_conf`` is the sum of the p_i of the ranges containing the guided agent
  at that node (the nodes its actions reach; 1 elsewhere and without a heuristic). Every
  node keeps the best safe roll-out (by the ego's reward) that passed through it, for
  completing a plan below the deepest node.

:func:`run` runs ``n_iter`` more iterations on a tree that may already hold earlier ones
(so a wall-time budget can call it in chunks).
"""

from __future__ import annotations

import math

from numba import njit

from ..game.dynamics import advance
from .rng import below
from .rollout import progress, range_pick, rollout
from ..game.safety import joint_step_safe, traffic_safe
from .tree import EGO, OPPONENT, UNSAFE, UNTRIED


@njit(cache=True, _nrt=False)
def _path_actions(T, node, seq):
    """Writes the actions from the root to ``node`` into ``seq [2, N]``."""
    n = node
    while T.parent[n] >= 0:
        d = T.depth[n] - 1
        seq[d % 2, d // 2] = T.act[n]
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
def attach_child(T, node, j, d):
    """Allocates the next free node as ``node``'s child by action ``j`` (``node`` at
    depth ``d``) and returns it (any tree with these fields)."""
    c = T.count[0]
    T.count[0] += 1
    T.child[node, j] = c
    T.nlive[node] += 1
    T.parent[c], T.depth[c], T.act[c] = node, d + 1, j
    return c


@njit(cache=True, _nrt=False)
def _expand(T, node, g, guide, p):
    """Tries untried actions of ``node`` until one is safe; returns the child or -1."""
    d = T.depth[node]
    t, who = d // 2, d % 2
    row = p.allowed[who, t]
    while T.ntried[node] < p.allowed_count[d]:
        j = _untried_action(T, node, row, p.actions.shape[0])
        T.ntried[node] += 1
        se, ve, so, vo = T.state[node, 0], T.state[node, 1], T.state[node, 2], T.state[node, 3]
        je = T.act[node]  # at an opponent node: the ego's action of this step
        if who == EGO:
            s1, v1 = advance(se, ve, p.actions[j], p.dt, g.vmax_e)
            if s1 > g.len_e or (g.traffic.pose.shape[0] > 0 and not traffic_safe(
                    g, EGO, t, se, ve, p.actions[j], p.dt, p.substeps)):
                T.child[node, j] = UNSAFE
                continue
        elif not (joint_step_safe(g, p.dt, p.substeps, se, ve, p.actions[je], so, vo,
                                  p.actions[j])
                  and (g.traffic.pose.shape[0] == 0 or traffic_safe(
                      g, OPPONENT, t, so, vo, p.actions[j], p.dt, p.substeps))):
            T.child[node, j] = UNSAFE
            continue
        c = attach_child(T, node, j, d)
        T.wconf[c] = 1.0
        T.mode[c] = T.mode[node]
        if who == EGO:
            for k in range(4):
                T.state[c, k] = T.state[node, k]
            T.last[c, 0], T.last[c, 1] = j, T.last[node, 1]
            T.acc[c, 0], T.acc[c, 1] = T.acc[node, 0], T.acc[node, 1]
            guided_s, guided_v = s1, v1
        else:
            ne_s, ne_v = advance(se, ve, p.actions[je], p.dt, g.vmax_e)
            no_s, no_v = advance(so, vo, p.actions[j], p.dt, g.vmax_o)
            T.state[c, 0], T.state[c, 1], T.state[c, 2], T.state[c, 3] = ne_s, ne_v, no_s, no_v
            T.last[c, 0], T.last[c, 1] = je, j
            # (acc + comfort) + progress: the summation order of every reported result
            T.acc[c, 0] = T.acc[node, 0] + p.comfort[je] + progress(ne_v, p)
            T.acc[c, 1] = T.acc[node, 1] + p.comfort[j] + progress(no_v, p)
            guided_s, guided_v = no_s, no_v
        if guide.agent == who:
            w, m = range_pick(t + 1, guided_s, guided_v, g, guide, p, T.rng)
            T.wconf[c] = w
            if m >= 0:
                T.mode[c] = m
        return c
    return -1


@njit(cache=True, _nrt=False)
def select_child(T, node, c_uct, who):
    """UCT among ``node``'s live children on mover ``who``'s searching reward (any tree
    with these fields: the pair's and the M-agent game's)."""
    best, pick = -1e300, -1
    explore = c_uct * math.sqrt(2.0 * math.log(max(T.visits[node], 1)))
    for j in range(T.child.shape[1]):
        c = T.child[node, j]
        if c < 0 or T.dead[c]:
            continue
        inv = 1.0 / T.visits[c]
        u = T.qs[c, who] * inv + explore * math.sqrt(inv)
        if u > best:
            best, pick = u, c
    return pick


@njit(cache=True, _nrt=False)
def _backprop(T, leaf, eg_e, eg_o, safe, seq, g):
    qe = g.gamma_e * eg_e + (1.0 - g.gamma_e) * eg_o
    qo = g.gamma_o * eg_o + (1.0 - g.gamma_o) * eg_e
    ee, oo, eo = eg_e * eg_e, eg_o * eg_o, eg_e * eg_o
    first_half = T.count[1] <= T.half[0]
    T.own[leaf] += 1
    n = leaf
    while n >= 0:
        T.visits[n] += 1
        w = T.wconf[n]  # 1 except at the nodes the guided agent's actions reach
        T.qs[n, 0] += w * qe
        T.qs[n, 1] += w * qo
        T.eg[n, 0] += eg_e
        T.eg[n, 1] += eg_o
        T.eg2[n, 0] += ee
        T.eg2[n, 1] += oo
        T.eg2[n, 2] += eo
        if first_half:
            T.first[n, 0] += eg_e
            T.first[n, 1] += eg_o
            T.first[n, 2] += 1.0
        if safe and qe > T.best_q[n]:
            T.best_q[n] = qe
            for t in range(seq.shape[1]):
                T.best_seq[n, 0, t], T.best_seq[n, 1, t] = seq[0, t], seq[1, t]
        n = T.parent[n]


@njit(cache=True, _nrt=False)
def _descend(T, g, guide, p, n2):
    """Selection and expansion from the root: the leaf where this iteration's roll-out
    starts (a dead node if the descent ran into one)."""
    node = 0
    while True:
        if T.depth[node] == n2:
            return node
        if T.ntried[node] < p.allowed_count[T.depth[node]]:
            leaf = _expand(T, node, g, guide, p)
            if leaf >= 0:
                return leaf
        if T.nlive[node] == 0:
            _kill(T, node, p)
            return node
        node = select_child(T, node, p.c_uct, T.depth[node] % 2)


@njit(cache=True, _nrt=False)
def run(n_iter, T, g, guide, p):
    """Runs ``n_iter`` more iterations with the tree's own generator ``T.rng``; returns
    the total iterations run on this tree."""
    n2 = 2 * p.horizon
    seq = T.seq
    cap = T.parent.shape[0]
    for _ in range(n_iter):
        if T.dead[0] or T.count[0] >= cap:
            break
        T.count[1] += 1
        leaf = _descend(T, g, guide, p, n2)
        _path_actions(T, leaf, seq)
        d = T.depth[leaf]
        if T.dead[leaf]:
            safe, eg_e, eg_o = False, 0.0, 0.0
        elif d == n2:
            safe = True
            eg_e, eg_o = T.acc[leaf, 0] / p.reward_scale, T.acc[leaf, 1] / p.reward_scale
        else:
            pending = T.act[leaf] if d % 2 == OPPONENT else -1
            safe, eg_e, eg_o = rollout(d // 2, pending, T.state[leaf], T.last[leaf],
                                       T.acc[leaf], T.mode[leaf], seq, g, guide, p, T.rng)
        _backprop(T, leaf, eg_e, eg_o, safe, seq, g)
    return T.count[1]
