"""The M-agent game's roll-out and replay (:mod:`planner.search.group_mcts`'s simulation):
the safety of one agent's step (path end, traffic) and of a pair's, the range pick
and the guided roll-out action of a predicted agent (:mod:`planner.search.rollout`'s rules
with an agent axis), the roll-out to the horizon and the replay of fixed sequences.
"""

from __future__ import annotations

from numba import njit

from ..game.dynamics import advance, pose
from .rng import below, uniform
from .rollout import mahalanobis2, pick_inside, step_egoism
from ..game.safety import pair_step_safe, traffic_clear
from .tree import RANGE_XY


@njit(cache=True, _nrt=False)
def pair_ok(g, i, j, p, si, vi, ai, sj, vj, aj):
    """Agents i and j clear of each other over one step."""
    return pair_step_safe(g.path[i], g.ds[i], g.length[i], g.vmax[i], g.hl[i], g.hw[i],
                          g.clear[i, j], g.path[j], g.ds[j], g.length[j], g.vmax[j], g.hl[j],
                          g.hw[j], g.clear[j, i], g.radius[i] + g.radius[j], p.dt,
                          p.substeps, si, vi, ai, sj, vj, aj)


@njit(cache=True, _nrt=False)
def own_ok(g, i, t, p, s, v, a):
    """Agent i stays on its path and clear of the traffic over step t."""
    s1, _ = advance(s, v, a, p.dt, g.vmax[i])
    if s1 > g.length[i]:
        return False
    return traffic_clear(g.traffic, i, t, g.path[i], g.ds[i], g.vmax[i], g.hl[i], g.hw[i],
                         g.radius[i], s, v, a, p.dt, p.substeps)


@njit(cache=True, _nrt=False)
def _point(g, guide, i, s, v):
    if guide.space == RANGE_XY:
        x, y, _ = pose(g.path[i], g.ds[i], s)
        return x, y
    return s, v


@njit(cache=True, _nrt=False)
def range_pick(t, i, s, v, g, guide, p, rng):
    """``(w_conf, mode)`` of agent i's state at step t (1-based)."""
    if not guide.guided[i]:
        return 1.0, -1
    x, y = _point(g, guide, i, s, v)
    w, chosen = 0.0, -1
    for k in range(guide.prob.shape[1]):
        pk = guide.prob[i, k]
        if pk > 0 and mahalanobis2(x - guide.mean[i, k, t - 1, 0],
                                   y - guide.mean[i, k, t - 1, 1],
                                   guide.inv[i, k, t - 1]) <= p.rho:
            w += pk
            if uniform(rng) * w < pk:
                chosen = k
    return w, chosen


@njit(cache=True, _nrt=False)
def _draw_mode(guide, i, rng):
    u, acc = uniform(rng), 0.0
    for k in range(guide.prob.shape[1]):
        acc += guide.prob[i, k]
        if u <= acc:
            return k
    return 0


@njit(cache=True, _nrt=False)
def _guided(t, i, s, v, last, mode, g, guide, p, rng):
    """Agent i's roll-out action in range ``mode`` at step t + 1 (see the module doc)."""
    row = last + 1
    n, best, best_j, inside = 0, 1e300, -1, 0
    for k in range(p.ncand[i, t, row]):
        j = p.cand[i, t, row, k]
        s1, v1 = advance(s, v, p.actions[j], p.dt, g.vmax[i])
        x, y = _point(g, guide, i, s1, v1)
        m2 = mahalanobis2(x - guide.mean[i, mode, t, 0], y - guide.mean[i, mode, t, 1],
                          guide.inv[i, mode, t])
        if m2 <= p.rho:
            n += 1
            inside |= 1 << j
        if m2 < best:
            best, best_j = m2, j
    return pick_inside(n, inside, best_j, p.actions.shape[0], rng)


@njit(cache=True, _nrt=False)
def rollout_group(T, leaf, g, guide, p):
    """Plays the leaf's remaining steps into ``T.seq``; returns whether it was safe
    (egoism so far, normalised, left in ``T.acc_s``)."""
    m_all = g.ds.shape[0]
    d = T.depth[leaf]
    t0, m0 = d // m_all, d % m_all
    for i in range(m_all):
        T.s[i], T.v[i] = T.state[leaf, i, 0], T.state[leaf, i, 1]
        T.lst[i], T.acc_s[i], T.md[i] = T.last[leaf, i], T.acc[leaf, i], T.mode[leaf, i]
        if guide.guided[i] and T.md[i] < 0:
            T.md[i] = _draw_mode(guide, i, T.rng)
    for t in range(t0, p.horizon):
        for i in range(m_all):
            if t == t0 and i < m0:
                T.j[i] = T.lst[i]  # chosen in the tree
            elif guide.guided[i]:
                T.j[i] = _guided(t, i, T.s[i], T.v[i], T.lst[i], T.md[i], g, guide, p, T.rng)
            else:
                row = T.lst[i] + 1
                T.j[i] = p.cand[i, t, row, below(T.rng, p.ncand[i, t, row])]
        for i in range(m_all):
            ai = p.actions[T.j[i]]
            if not own_ok(g, i, t, p, T.s[i], T.v[i], ai):
                return False
            for k in range(i):
                if not pair_ok(g, k, i, p, T.s[k], T.v[k], p.actions[T.j[k]], T.s[i],
                               T.v[i], ai):
                    return False
        for i in range(m_all):
            T.s[i], T.v[i] = advance(T.s[i], T.v[i], p.actions[T.j[i]], p.dt, g.vmax[i])
            T.acc_s[i] += step_egoism(T.j[i], T.v[i], p)
            T.seq[i, t] = T.j[i]
            T.lst[i] = T.j[i]
    return True


@njit(cache=True, _nrt=False)
def play_group(g, seqs, p, states, eg):
    """Plays action-index sequences ``seqs [M, N]`` from ``g.state0`` into ``states
    [N + 1, M, 2]`` and the raw egoism sums ``eg [M]``; returns whether it was safe (the
    whole sequence is played even after an unsafe step)."""
    m_all = g.ds.shape[0]
    safe = True
    for i in range(m_all):
        states[0, i, 0], states[0, i, 1] = g.state0[i, 0], g.state0[i, 1]
        eg[i] = 0.0
    for t in range(seqs.shape[1]):
        for i in range(m_all):
            si, vi, ai = states[t, i, 0], states[t, i, 1], p.actions[seqs[i, t]]
            if not own_ok(g, i, t, p, si, vi, ai):
                safe = False
            for k in range(i):
                if not pair_ok(g, k, i, p, states[t, k, 0], states[t, k, 1],
                               p.actions[seqs[k, t]], si, vi, ai):
                    safe = False
        for i in range(m_all):
            s1, v1 = advance(states[t, i, 0], states[t, i, 1], p.actions[seqs[i, t]], p.dt,
                             g.vmax[i])
            states[t + 1, i, 0], states[t + 1, i, 1] = s1, v1
            eg[i] += step_egoism(seqs[i, t], v1, p)
    return safe
