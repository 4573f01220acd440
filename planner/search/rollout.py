"""Compiled roll-out and reward (paper Algorithm 1's simulation, Sec. III-B, Sec. VI).

**Reward.** Per step each agent's egoism features are comfort ``theta_c exp(-alpha a^2)``
(a table per action, :attr:`SearchParams.comfort`) and progress ``theta_p (1 -
exp(-beta v_{t+1}^2))``; each agent's reward is ``gamma R_egoism(self) + (1 - gamma)
R_egoism(other)``, divided by ``N sum theta`` so that it lies in [0, 1].

**Roll-out** to the horizon with random actions changing by at most ``j_comf`` per step
(the precomputed candidate lists). With a heuristic the guided agent's actions are drawn
among those that keep it inside the confidence range of the node's mode (the mode drawn,
with weights p_i, among the ranges containing the node; for a node in none, a mode drawn
by p_i), else the action nearest (Mahalanobis) to that mode. An unsafe roll-out scores 0
for both agents (Algorithm 1).
"""

from __future__ import annotations

import math

from numba import njit

from ..game.dynamics import advance, pose
from .rng import below, uniform
from ..game.safety import joint_step_safe, traffic_safe
from .tree import EGO, OPPONENT, RANGE_XY


@njit(cache=True, _nrt=False)
def progress(v1, p):
    """The progress feature of a speed ``v1`` reached at the end of a step."""
    return p.theta_progress * (1.0 - math.exp(-p.beta * v1 * v1))


@njit(cache=True, _nrt=False)
def step_egoism(j, v1, p):
    """One agent's raw egoism of one step: the comfort of action index ``j`` plus the
    progress of the speed ``v1`` it reaches."""
    return p.comfort[j] + progress(v1, p)


@njit(cache=True, _nrt=False)
def mahalanobis2(d0, d1, inv):
    """``d^T inv d`` for a 2-vector and a flat ``[4]`` inverse covariance."""
    return d0 * (inv[0] * d0 + inv[1] * d1) + d1 * (inv[2] * d0 + inv[3] * d1)


@njit(cache=True, _nrt=False)
def _range_point(g, guide, agent, s, v):
    """The point a confidence range tests: (s, v), or the world position."""
    if guide.space == RANGE_XY:
        path, ds = (g.path_e, g.ds_e) if agent == EGO else (g.path_o, g.ds_o)
        x, y, _ = pose(path, ds, s)
        return x, y
    return s, v


@njit(cache=True, _nrt=False)
def range_pick(t, s, v, g, guide, p, rng):
    """``(w_conf, mode)`` of the guided agent's state at step ``t`` (1-based): the summed
    probability of the ranges containing it and one of them drawn by probability (-1 if
    none; ``(1, -1)`` without a heuristic)."""
    if guide.prob.shape[0] == 0:
        return 1.0, -1
    x, y = _range_point(g, guide, guide.agent, s, v)
    w, chosen = 0.0, -1
    for i in range(guide.prob.shape[0]):
        if mahalanobis2(x - guide.mean[i, t - 1, 0], y - guide.mean[i, t - 1, 1],
                        guide.inv[i, t - 1]) <= p.rho:
            w += guide.prob[i]
            if uniform(rng) * w < guide.prob[i]:  # weighted reservoir draw
                chosen = i
    return w, chosen


@njit(cache=True, _nrt=False)
def _draw_mode(prob, rng):
    u, acc = uniform(rng), 0.0
    for i in range(prob.shape[0]):
        acc += prob[i]
        if u <= acc:
            return i
    return prob.shape[0] - 1


@njit(cache=True, _nrt=False)
def random_action(p, agent, t, last, rng):
    """A random action of ``agent`` at step ``t`` after action index ``last`` (-1: none)."""
    row = last + 1
    return p.cand[agent, t, row, below(rng, p.ncand[agent, t, row])]


@njit(cache=True, _nrt=False)
def guided_action(t, s, v, last, mode, g, guide, p, rng):
    """An action keeping the guided agent in range ``mode`` at step ``t + 1`` (0-based t):
    a random one among the candidates that do, else the candidate nearest to the mode."""
    agent = guide.agent
    vmax = g.vmax_e if agent == EGO else g.vmax_o
    row = last + 1
    n, best, best_j, inside = 0, 1e300, -1, 0
    for k in range(p.ncand[agent, t, row]):
        j = p.cand[agent, t, row, k]
        s1, v1 = advance(s, v, p.actions[j], p.dt, vmax)
        x, y = _range_point(g, guide, agent, s1, v1)
        m2 = mahalanobis2(x - guide.mean[mode, t, 0], y - guide.mean[mode, t, 1],
                          guide.inv[mode, t])
        if m2 <= p.rho:
            n += 1
            inside |= 1 << j
        if m2 < best:
            best, best_j = m2, j
    return pick_inside(n, inside, best_j, p.actions.shape[0], rng)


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
def _step_safe(g, p, t, se, ve, ae, so, vo, ao):
    """Joint step ``t`` safe between the two and against the traffic."""
    if not joint_step_safe(g, p.dt, p.substeps, se, ve, ae, so, vo, ao):
        return False
    if g.traffic.pose.shape[0] == 0:
        return True
    return (traffic_safe(g, EGO, t, se, ve, ae, p.dt, p.substeps)
            and traffic_safe(g, OPPONENT, t, so, vo, ao, p.dt, p.substeps))


@njit(cache=True, _nrt=False)
def rollout(t0, pending, st, last, acc, mode, seq, g, guide, p, rng):
    """Plays joint steps ``t0..N-1`` into ``seq [2, N]`` from state ``st [4]`` with the
    agents' previous actions ``last [2]`` and egoism so far ``acc [2]``; ``pending``: the
    ego's action already chosen at step ``t0`` (-1: none); ``rng``: the tree's generator
    (:mod:`planner.search.rng`). Returns ``(safe, eg_E,
    eg_O)``, the normalised egoism of both (0, 0 when unsafe)."""
    se, ve, so, vo = st[0], st[1], st[2], st[3]
    le, lo = last[0], last[1]
    acc_e, acc_o = acc[0], acc[1]
    guided = guide.prob.shape[0] > 0
    if guided and mode < 0:
        mode = _draw_mode(guide.prob, rng)
    for t in range(t0, p.horizon):
        if t == t0 and pending >= 0:
            je = pending
        elif guided and guide.agent == EGO:
            je = guided_action(t, se, ve, le, mode, g, guide, p, rng)
        else:
            je = random_action(p, EGO, t, le, rng)
        if guided and guide.agent == OPPONENT:
            jo = guided_action(t, so, vo, lo, mode, g, guide, p, rng)
        else:
            jo = random_action(p, OPPONENT, t, lo, rng)
        ae, ao = p.actions[je], p.actions[jo]
        if not _step_safe(g, p, t, se, ve, ae, so, vo, ao):
            return False, 0.0, 0.0
        se, ve = advance(se, ve, ae, p.dt, g.vmax_e)
        so, vo = advance(so, vo, ao, p.dt, g.vmax_o)
        acc_e += step_egoism(je, ve, p)
        acc_o += step_egoism(jo, vo, p)
        seq[0, t], seq[1, t] = je, jo
        le, lo = je, jo
    return True, acc_e / p.reward_scale, acc_o / p.reward_scale


@njit(cache=True, _nrt=False)
def play(g, ego_seq, opp_seq, p, states):
    """Plays fixed action-index sequences ``[N]`` from ``g.state0``, writing the states
    into ``states [N + 1, 4]``; returns ``(safe, egoism_ego, egoism_opp)`` (raw sums, the
    whole sequence played even after an unsafe step)."""
    se, ve, so, vo = g.state0[0], g.state0[1], g.state0[2], g.state0[3]
    states[0, 0], states[0, 1], states[0, 2], states[0, 3] = se, ve, so, vo
    safe, fe, fo = True, 0.0, 0.0
    for t in range(ego_seq.shape[0]):
        je, jo = ego_seq[t], opp_seq[t]
        ae, ao = p.actions[je], p.actions[jo]
        if not _step_safe(g, p, t, se, ve, ae, so, vo, ao):
            safe = False
        se, ve = advance(se, ve, ae, p.dt, g.vmax_e)
        so, vo = advance(so, vo, ao, p.dt, g.vmax_o)
        fe += step_egoism(je, ve, p)
        fo += step_egoism(jo, vo, p)
        states[t + 1, 0], states[t + 1, 1], states[t + 1, 2], states[t + 1, 3] = se, ve, so, vo
    return safe, fe, fo
