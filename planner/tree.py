"""The compiled search loop over the arrays of :func:`planner.kernel.make_tree`.

See :mod:`planner.kernel` for the algorithm; this module holds expansion, selection,
back-propagation and the iteration loop, which runs ``n_iter`` more iterations on a tree
that may already hold earlier ones (so a wall-time budget can call it in chunks).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dynamics import advance, joint_step_safe
from .kernel import (C_UCT, DT, GUIDED, HORIZON, SUBSTEPS, _features, _range_pick, _rewards,
                     _rollout)


@njit(cache=True)
def _path_actions(node, parent, depth, act, seq):
    """Writes the actions from the root to ``node`` into ``seq [2, N]``."""
    n = node
    while parent[n] >= 0:
        d = depth[n] - 1
        seq[d % 2, d // 2] = act[n]
        n = parent[n]


@njit(cache=True)
def _kill(node, parent, dead, nlive, ntried, allowed_count, depth):
    """Marks ``node`` dead and propagates to ancestors left with no live child."""
    n = node
    while n >= 0:
        dead[n] = True
        p = parent[n]
        if p < 0:
            return
        nlive[p] -= 1
        if nlive[p] > 0 or ntried[p] < allowed_count[depth[p]]:
            return
        n = p


@njit(cache=True)
def _expand(node, T, g_pe, g_po, dims, vmax, actions, allowed, allowed_count, rmean, rinv,
            rprob, P):
    """Tries untried actions of ``node`` until one is safe; returns the child or -1."""
    parent, depth, act, child = T[0], T[1], T[2], T[3]
    ntried, nlive, state, last, acc = T[4], T[5], T[6], T[7], T[8]
    mode, wconf, count = T[9], T[10], T[11]
    d = depth[node]
    t = d // 2
    who = d % 2
    row = allowed[who, t]
    while ntried[node] < allowed_count[d]:
        k = 0
        for j in range(actions.shape[0]):
            if row[j] and child[node, j] == -1:
                k += 1
        r = int(np.random.random() * k)
        j = -1
        for jj in range(actions.shape[0]):
            if row[jj] and child[node, jj] == -1:
                if r == 0:
                    j = jj
                    break
                r -= 1
        ntried[node] += 1
        se, ve, so, vo = state[node, 0], state[node, 1], state[node, 2], state[node, 3]
        if who == 0:
            s1, v1 = advance(se, ve, actions[j], P[DT], vmax[0])
            if s1 > dims[2]:
                child[node, j] = -2
                continue
        else:
            ae, ao = actions[act[node]], actions[j]  # the ego's action is this node's
            if not joint_step_safe(g_pe, g_po, dims, P[DT], int(P[SUBSTEPS]), vmax[0],
                                   vmax[1], se, ve, ae, so, vo, ao):
                child[node, j] = -2
                continue
        c = count[0]
        count[0] += 1
        child[node, j] = c
        nlive[node] += 1
        parent[c], depth[c], act[c] = node, d + 1, j
        wconf[c] = 1.0
        if who == 0:
            state[c] = state[node]
            last[c, 0], last[c, 1] = j, last[node, 1]
            acc[c] = acc[node]
            mode[c] = mode[node]
            if P[GUIDED] == 0.0:
                w, m = _range_pick(t + 1, s1, v1, g_pe, dims[0], rmean, rinv, rprob, P)
                wconf[c] = w
                if m >= 0:
                    mode[c] = m
        else:
            ne_s, ne_v = advance(se, ve, ae, P[DT], vmax[0])
            no_s, no_v = advance(so, vo, ao, P[DT], vmax[1])
            state[c, 0], state[c, 1], state[c, 2], state[c, 3] = ne_s, ne_v, no_s, no_v
            last[c, 0], last[c, 1] = act[node], j
            acc[c, 0] = acc[node, 0] + _features(ae, ne_v, P)
            acc[c, 1] = acc[node, 1] + _features(ao, no_v, P)
            mode[c] = mode[node]
            if P[GUIDED] == 1.0:
                w, m = _range_pick(t + 1, no_s, no_v, g_po, dims[1], rmean, rinv, rprob, P)
                wconf[c] = w
                if m >= 0:
                    mode[c] = m
        return c
    return -1


@njit(cache=True)
def _select_child(node, child, dead, visits, qs, depth, c_uct):
    who = depth[node] % 2
    best, pick = -1e300, -1
    lnp = math.log(max(visits[node], 1))
    for j in range(child.shape[1]):
        c = child[node, j]
        if c < 0 or dead[c]:
            continue
        u = qs[c, who] / visits[c] + c_uct * math.sqrt(2.0 * lnp / visits[c])
        if u > best:
            best, pick = u, c
    return pick


@njit(cache=True)
def _backprop(leaf, qe, qo, safe, seq, parent, depth, visits, own, q, qs, wconf, best_q,
              best_seq):
    own[leaf] += 1
    n = leaf
    while n >= 0:
        visits[n] += 1
        w = wconf[n]  # 1 except at the nodes the guided agent's actions reach
        q[n, 0] += qe
        q[n, 1] += qo
        qs[n, 0] += w * qe
        qs[n, 1] += w * qo
        if safe and qe > best_q[n]:
            best_q[n] = qe
            best_seq[n] = seq
        n = parent[n]


@njit(cache=True)
def run(n_iter, parent, depth, act, child, ntried, nlive, dead, visits, own, q, qs, state,
        last, acc, mode, wconf, best_q, best_seq, count, g_pe, g_po, dims, vmax, gamma,
        actions, allowed, allowed_count, cand, ncand, rmean, rinv, rprob, P, seed):
    """Runs ``n_iter`` iterations (seeding numba's generator when ``seed >= 0``)."""
    if seed >= 0:
        np.random.seed(seed)
    T = (parent, depth, act, child, ntried, nlive, state, last, acc, mode, wconf, count)
    n2 = 2 * int(P[HORIZON])
    seq = np.zeros((2, int(P[HORIZON])), np.int8)
    cap = parent.shape[0]
    for _ in range(n_iter):
        if dead[0] or count[0] >= cap:
            break
        count[1] += 1
        node = 0
        leaf = -1
        while True:
            if depth[node] == n2:
                leaf = node
                break
            if ntried[node] < allowed_count[depth[node]]:
                leaf = _expand(node, T, g_pe, g_po, dims, vmax, actions, allowed,
                               allowed_count, rmean, rinv, rprob, P)
                if leaf >= 0:
                    break
            if nlive[node] == 0:
                _kill(node, parent, dead, nlive, ntried, allowed_count, depth)
                leaf = node
                break
            node = _select_child(node, child, dead, visits, qs, depth, P[C_UCT])
        _path_actions(leaf, parent, depth, act, seq)
        if dead[leaf]:
            safe, qe, qo = False, 0.0, 0.0
        elif depth[leaf] == n2:
            safe = True
            qe, qo = _rewards(acc[leaf, 0], acc[leaf, 1], gamma, P)
        else:
            d = depth[leaf]
            pending = act[leaf] if d % 2 == 1 else -1
            safe, qe, qo = _rollout(d // 2, pending, state[leaf], last[leaf], acc[leaf],
                                    mode[leaf], seq, g_pe, g_po, dims, vmax, gamma, actions,
                                    cand, ncand, rmean, rinv, rprob, P)
        _backprop(leaf, qe, qo, safe, seq, parent, depth, visits, own, q, qs, wconf, best_q,
                  best_seq)
    return count[1]
