"""Compiled roll-out, reward and replay of the game of M agents (paper Algorithm 1's
simulation, Sec. III-B, Sec. VI).

**Reward.** Per step each agent's egoism features are comfort ``theta_c exp(-alpha a^2)``
(a table per action, :attr:`SearchParams.comfort`) and progress ``w_t (1 -
exp(-beta v_{t+1}^2))`` (``w_t = theta_p``, the last step's ``theta_p (1 + K)`` with
the tail of :class:`planner.game.config.RewardConfig`); agent i's reward is ``gamma_i R_egoism(i) + (1 - gamma_i)
mean_{j != i} R_egoism(j)`` (:func:`planner.game.rewards`; at M = 2 the paper's ``gamma
R_egoism(self) + (1 - gamma) R_egoism(other)``), divided by ``N sum theta + K theta_p``
(:attr:`planner.game.config.PlannerConfig.reward_scale`) so that it lies in [0, 1].

**Roll-out** to the horizon with random actions changing by at most ``j_comf`` per step
(the precomputed candidate lists). A guided agent's actions are drawn among those that
keep it inside the confidence range of its node's mode (the mode drawn, with weights
p_i, among the ranges containing the node; for a node in none, a mode drawn by p_i),
else the action nearest (Mahalanobis) to that mode. A drawn action that would carry an
agent past the stop point it owes, or above its speed envelope (a turn's speed,
:mod:`planner.game.curves`), is replaced by the fastest that does not
(:func:`limit_action`: roll-outs heed stop lines and turns, as a driver does, rather
than count every line crossed as a crash). Every step checks each agent's own
constraints (its stop line and envelope among them) and every pair
(:func:`planner.game.safety.step_clear`); an unsafe roll-out
scores 0 for all (Algorithm 1).
"""

from __future__ import annotations

import math

from numba import njit

from ..game.dynamics import advance, pose
from ..game.safety import limit_after, move_clear, others_clear, start_limit, within_limit
from .rng import below, uniform
from .tree import RANGE_XY


@njit(cache=True, _nrt=False)
def progress(v1, t, p):
    """The progress feature of a speed ``v1`` reached at the end of step ``t`` (0-based;
    the last step's weight holds the value beyond the horizon)."""
    return p.progress_w[t] * (1.0 - math.exp(-p.beta * v1 * v1))


@njit(cache=True, _nrt=False)
def step_egoism(j, v1, t, p):
    """One agent's raw egoism of step ``t``: the comfort of action index ``j`` plus the
    progress of the speed ``v1`` it reaches."""
    return p.comfort[j] + progress(v1, t, p)


@njit(cache=True, inline="always", _nrt=False)
def agent_reward(gamma, eg, i, m):
    """Agent i's reward ``gamma_i eg_i + (1 - gamma_i) mean_{k != i} eg_k`` from the
    egoism ``eg [M]`` (the others summed one by one: at M = 2 exactly the other's, as
    :func:`planner.game.rewards`); ``m``: M, ``len(SearchParams.agents)`` in the kernels
    so that the loop unrolls and the mean's division folds away at M = 2."""
    others = 0.0
    for k in range(m):
        if k != i:
            others += eg[k]
    return gamma[i] * eg[i] + (1.0 - gamma[i]) * (others / (m - 1))


@njit(cache=True, _nrt=False)
def mahalanobis2(d0, d1, inv):
    """``d^T inv d`` for a 2-vector and a flat ``[4]`` inverse covariance."""
    return d0 * (inv[0] * d0 + inv[1] * d1) + d1 * (inv[2] * d0 + inv[3] * d1)


@njit(cache=True, _nrt=False)
def _point(g, guide, i, s, v):
    """The point agent i's confidence ranges test: (s, v), or the world position."""
    if guide.space == RANGE_XY:
        x, y, _ = pose(g.path[i], g.ds[i], s)
        return x, y
    return s, v


@njit(cache=True, _nrt=False)
def range_pick(t, i, s, v, g, guide, p, rng):
    """``(w_conf, mode)`` of agent i's state at step ``t`` (1-based): the summed
    probability of its ranges containing it and one of them drawn by probability (-1 if
    none; ``(1, -1)`` for an unguided agent)."""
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
            if uniform(rng) * w < pk:  # weighted reservoir draw
                chosen = k
    return w, chosen


@njit(cache=True, _nrt=False)
def draw_mode(guide, i, rng):
    """One of agent i's modes drawn by probability (the last one with a positive
    probability if rounding leaves the draw above their sum)."""
    u, acc, last = uniform(rng), 0.0, 0
    for k in range(guide.prob.shape[1]):
        pk = guide.prob[i, k]
        if pk > 0:
            acc += pk
            last = k
            if u <= acc:
                return k
    return last


@njit(cache=True, inline="always", _nrt=False)
def pick_inside(n, inside, best_j, n_actions, rng):
    """A uniform draw among the ``n`` actions whose bits are set in ``inside`` (those
    keeping the agent in range), else ``best_j`` (the nearest to the mode)."""
    if n == 0:
        return best_j
    r = below(rng, n)
    for j in range(n_actions):
        if inside & (1 << j):
            if r == 0:
                return j
            r -= 1
    return best_j


@njit(cache=True, _nrt=False)
def guided_action(t, i, W, g, guide, p, rng):
    """Agent i's roll-out action from its state ``(W.s[i], W.v[i])`` keeping it in its
    range ``mode = W.md[i]`` at step ``t + 1`` (0-based t) after its action index
    ``W.lst[i]``: a random one among the candidates that do, else the candidate nearest
    to the mode."""
    s, v, mode = W.s[i], W.v[i], W.md[i]
    row = W.lst[i] + 1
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
def random_action(p, i, t, last, rng):
    """A random action of agent i at step ``t`` after action index ``last`` (-1: none)."""
    row = last + 1
    return p.cand[i, t, row, below(rng, p.ncand[i, t, row])]


@njit(cache=True, _nrt=False)
def limit_action(t, i, s, v, last, lim, g, p):
    """The roll-out's action for agent i when the one drawn would leave its limit ``lim``
    (an owed stop point) behind or out of braking reach, or its speed envelope: the
    fastest candidate after ``last`` that does not (a driver who heeds the line and the
    turns, coming to rest at the line), else the hardest brake among them; and whether
    it keeps to the limit (``False`` for that brake: every candidate was tested and
    none does)."""
    row = last + 1
    best_j, best_a, low_j, low_a = -1, -1e300, -1, 1e300
    for k in range(p.ncand[i, t, row]):
        j = p.cand[i, t, row, k]
        a = p.actions[j]
        if a < low_a:
            low_j, low_a = j, a
        if a > best_a:
            s1, v1 = advance(s, v, a, p.dt, g.vmax[i])
            if within_limit(g, i, (s, v, a, s1, v1), lim, p.dt, p.substeps):
                best_j, best_a = j, a
    return (best_j, True) if best_j >= 0 else (low_j, False)


@njit(cache=True, _nrt=False)
def _start(T, W, leaf, guide, m_all):
    """Loads the leaf's state into the roll-out's scratch rows."""
    for i in range(m_all):
        W.s[i], W.v[i] = T.state[leaf, i, 0], T.state[leaf, i, 1]
        W.lim[i] = T.limit[leaf, i]
        W.lst[i], W.e[i], W.md[i] = T.last[leaf, i], T.acc[leaf, i], T.mode[leaf, i]
        if guide.guided[i] and W.md[i] < 0:
            W.md[i] = draw_mode(guide, i, T.rng)


@njit(cache=True, inline="always", _nrt=False)
def rollout(T, W, leaf, g, guide, p):
    """Plays the leaf's remaining joint steps into ``W.seq``; returns whether they were
    safe (the raw egoism so far left in ``W.e``). At an inner layer of a step the agents
    that moved in the tree keep their actions (``last``)."""
    m_all = len(p.agents)
    d = T.depth[leaf]
    t0, m0 = d // m_all, d % m_all
    _start(T, W, leaf, guide, m_all)
    for t in range(t0, p.horizon):
        within = True  # every agent's step within its limit (each tested once)
        for i in range(m_all):
            in_tree = t == t0 and i < m0  # chosen in the tree, its limit tested there
            if in_tree:
                j = W.lst[i]
            elif guide.guided[i]:
                j = guided_action(t, i, W, g, guide, p, T.rng)
            else:
                j = random_action(p, i, t, W.lst[i], T.rng)
            W.s1[i], W.v1[i] = advance(W.s[i], W.v[i], p.actions[j], p.dt, g.vmax[i])
            ok = in_tree or within_limit(g, i, (W.s[i], W.v[i], p.actions[j], W.s1[i],
                                                W.v1[i]), W.lim[i], p.dt, p.substeps)
            # a drawn action past the stop point or above the envelope is replaced; one
            # past the path's end is left to fail, as it always has
            if not ok and (W.lim[i] < g.length[i] or W.s1[i] <= g.length[i]):
                j, ok = limit_action(t, i, W.s[i], W.v[i], W.lst[i], W.lim[i], g, p)
                W.s1[i], W.v1[i] = advance(W.s[i], W.v[i], p.actions[j], p.dt, g.vmax[i])
            within = within and ok
            W.j[i] = j
            W.a[i] = p.actions[j]
        if not within:
            return False
        for i in range(m_all):
            if not others_clear(g, t, i, (W.s, W.v, W.a, W.s1), p.dt, p.substeps):
                return False
        for i in range(m_all):
            W.s[i], W.v[i] = W.s1[i], W.v1[i]
            W.lim[i] = limit_after(g, i, W.lim[i], W.s[i], W.v[i])
            W.e[i] += step_egoism(W.j[i], W.v[i], t, p)
            W.seq[i, t] = W.j[i]
            W.lst[i] = W.j[i]
    return True


@njit(cache=True, _nrt=False)
def play(g, seqs, p, states, eg, work):
    """Plays action-index sequences ``seqs [M, N]`` from ``g.state0`` into ``states [N +
    1, M, 2]`` and the raw egoism sums ``eg [M]`` (``work [5, M]``: scratch); returns
    whether it was safe (the whole sequence is played even after an unsafe step)."""
    m_all = len(p.agents)
    safe = True
    s, v, a, s1, lim = work[0], work[1], work[2], work[3], work[4]
    for i in range(m_all):
        states[0, i, 0], states[0, i, 1] = g.state0[i, 0], g.state0[i, 1]
        eg[i] = 0.0
        lim[i] = start_limit(g, i)
    for t in range(seqs.shape[1]):
        for i in range(m_all):
            s[i], v[i], a[i] = states[t, i, 0], states[t, i, 1], p.actions[seqs[i, t]]
            s1[i], states[t + 1, i, 1] = advance(s[i], v[i], a[i], p.dt, g.vmax[i])
            states[t + 1, i, 0] = s1[i]
        for i in range(m_all):
            if safe and not move_clear(g, t, i, (s, v, a, s1), states[t + 1, i, 1], lim[i],
                                      p.dt, p.substeps):
                safe = False
        for i in range(m_all):
            eg[i] += step_egoism(seqs[i, t], states[t + 1, i, 1], t, p)
            lim[i] = limit_after(g, i, lim[i], s1[i], states[t + 1, i, 1])
    return safe
