"""The compiled search (paper Algorithms 1 and 2) over a struct-of-arrays tree.

Layers alternate: nodes at even depth ``2t`` are *ego nodes* (state ``x_t``, the ego to
move), at odd depth ``2t + 1`` *opponent nodes* (the ego's step-t action chosen, the
state still ``x_t``). An opponent action completes the joint step and creates the ego
node at depth ``2t + 2`` with state ``x_{t+1}``. Depth ``2N`` is terminal.

* **Selection**: UCT on the mover's searching reward, ``Q_s/C + c sqrt(2 ln C(parent) /
  C)`` (``Q_s^E`` below ego nodes, ``Q_s^O`` below opponent nodes); rewards are in [0, 1].
* **Expansion**: a random untried action of the mover; an unsafe child (ego leaving its
  path; for opponent actions, a collision at any sub-step or either vehicle leaving its
  path) is never created and the next untried action is tried (Algorithm 2). A node all
  of whose actions are unsafe is *dead*; dead nodes are skipped by selection, and a
  parent whose children are all dead dies too. A dead root means no safe plan exists.
* **Roll-out** to the horizon with random actions changing by at most ``j_comf`` per
  step; with a heuristic the opponent's actions are drawn among those that keep it inside
  the confidence range of the node's mode (the mode drawn, with weights p_i, among the
  ranges containing the node; for a node in none, a mode drawn by p_i), else the action
  nearest (Mahalanobis) to that mode. An unsafe roll-out scores 0 for both (Algorithm 1).
* **Back-propagation** of ``q`` and ``q_s = w_conf q`` where ``w_conf`` is the sum of the
  p_i of the ranges containing the guided agent at that node (the nodes its actions
  reach; 1 elsewhere and without a heuristic). Every node keeps the best safe roll-out (by the
  ego's reward) that passed through it, for completing a plan below the deepest node.

The confidence ranges describe one agent, ``P[GUIDED]`` (1: the opponent, the paper's
case; 0: the ego, for the opponent's own planner): ``w_conf`` is computed at the nodes
reached by that agent's actions (for the ego, from its state after its action) and the
roll-out guidance applies to that agent.

Roll-out actions come from candidate lists ``cand [2, N, A + 1, A]`` / ``ncand [2, N,
A + 1]`` (per agent, step and previous action index + 1), precomputed from ``allowed``
and ``j_comf`` by :func:`planner.search.candidates`. ``allowed [2, N, A]`` masks the actions each agent may take at each step (all for the
joint search; a single fixed action for the other agent in a best-response search).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .dynamics import advance, joint_step_safe, mahalanobis2, pose

# Indices into the parameter vector P.
DT, C_UCT, RHO, JCOMF, ALPHA, BETA, TH0, TH1, RSCALE, SUBSTEPS, SPACE, HORIZON, GUIDED = \
    range(13)
N_PARAMS = 13


def make_tree(capacity: int, n_actions: int, horizon: int) -> dict:
    """Preallocated node arrays for ``capacity`` nodes."""
    f8, i4 = np.float64, np.int32
    return {
        "parent": np.full(capacity, -1, i4), "depth": np.zeros(capacity, i4),
        "act": np.full(capacity, -1, i4), "child": np.full((capacity, n_actions), -1, i4),
        "ntried": np.zeros(capacity, i4), "nlive": np.zeros(capacity, i4),
        "dead": np.zeros(capacity, np.bool_), "visits": np.zeros(capacity, i4),
        "own": np.zeros(capacity, i4), "q": np.zeros((capacity, 2), f8),
        "qs": np.zeros((capacity, 2), f8), "state": np.zeros((capacity, 4), f8),
        "last": np.full((capacity, 2), -1.0, f8), "acc": np.zeros((capacity, 2), f8),
        "mode": np.full(capacity, -1, i4), "wconf": np.ones(capacity, f8),
        "best_q": np.full(capacity, -1.0, f8),
        "best_seq": np.zeros((capacity, 2, horizon), np.int8),
        "count": np.zeros(2, np.int64),  # [nodes used, iterations run]
    }


@njit(cache=True)
def _features(a, v1, P):
    return P[TH0] * math.exp(-P[ALPHA] * a * a) + P[TH1] * (1.0 - math.exp(-P[BETA] * v1 * v1))


@njit(cache=True)
def _rewards(accE, accO, gamma, P):
    rs = P[RSCALE]
    qe = (gamma[0] * accE + (1.0 - gamma[0]) * accO) / rs
    qo = (gamma[1] * accO + (1.0 - gamma[1]) * accE) / rs
    return qe, qo


@njit(cache=True)
def _range_pick(t, so, vo, path_o, ds_o, rmean, rinv, rprob, P):
    """``(w_conf, mode)`` of an opponent state at step ``t`` (1-based); mode -1 if none."""
    w, chosen = 0.0, -1
    if rprob.shape[0] == 0:
        return 1.0, -1
    if P[SPACE] == 1.0:
        x, y, _ = pose(path_o, ds_o, so)
    else:
        x, y = so, vo
    for i in range(rprob.shape[0]):
        if mahalanobis2(x - rmean[i, t - 1, 0], y - rmean[i, t - 1, 1], rinv[i, t - 1]) <= P[RHO]:
            w += rprob[i]
            if np.random.random() * w < rprob[i]:  # weighted reservoir draw
                chosen = i
    return w, chosen


@njit(cache=True)
def _draw_mode(rprob):
    u, acc = np.random.random(), 0.0
    for i in range(rprob.shape[0]):
        acc += rprob[i]
        if u <= acc:
            return i
    return rprob.shape[0] - 1


@njit(cache=True)
def _random_action(cand, ncand, agent, t, last):
    """A random action of ``agent`` at step ``t`` after action index ``last`` (-1: none),
    from the precomputed candidate lists (allowed and within ``j_comf`` of ``last``; any
    allowed action where none is within it)."""
    row = last + 1
    return cand[agent, t, row, int(np.random.random() * ncand[agent, t, row])]


@njit(cache=True)
def _guided_m2(t, s, v, a, path, ds, vmax, rmean, rinv, mode, P):
    s1, v1 = advance(s, v, a, P[DT], vmax)
    if P[SPACE] == 1.0:
        x, y, _ = pose(path, ds, s1)
    else:
        x, y = s1, v1
    return mahalanobis2(x - rmean[mode, t, 0], y - rmean[mode, t, 1], rinv[mode, t])


@njit(cache=True)
def _guided_action(t, s, v, last, mode, agent, cand, ncand, actions, path, ds, vmax, rmean,
                   rinv, P):
    """An action keeping the guided agent in range ``mode`` at step ``t + 1`` (0-based t):
    a random one among the candidates that do, else the candidate nearest to the mode."""
    row = last + 1
    n, best, best_j, inside = 0, 1e300, -1, 0
    for k in range(ncand[agent, t, row]):
        j = cand[agent, t, row, k]
        m2 = _guided_m2(t, s, v, actions[j], path, ds, vmax, rmean, rinv, mode, P)
        if m2 <= P[RHO]:
            n += 1
            inside |= 1 << j
        if m2 < best:
            best, best_j = m2, j
    if n == 0:
        return best_j
    r = int(np.random.random() * n)
    for j in range(actions.shape[0]):
        if inside & (1 << j):
            if r == 0:
                return j
            r -= 1
    return best_j


@njit(cache=True)
def _rollout(t0, pending, st, last, acc, mode, seq, g_pe, g_po, dims, vmax, gamma, actions,
             cand, ncand, rmean, rinv, rprob, P):
    """Plays joint steps ``t0..N-1`` into ``seq [2, N]``; returns ``(safe, qE, qO)``.
    ``last [2]`` holds the agents' previous action indices (-1: none)."""
    se, ve, so, vo = st[0], st[1], st[2], st[3]
    le, lo = int(last[0]), int(last[1])
    accE, accO = acc[0], acc[1]
    n = int(P[HORIZON])
    guided = rprob.shape[0] > 0
    gi = int(P[GUIDED])
    if guided and mode < 0:
        mode = _draw_mode(rprob)
    for t in range(t0, n):
        if t == t0 and pending >= 0:
            je = pending
        elif guided and gi == 0:
            je = _guided_action(t, se, ve, le, mode, 0, cand, ncand, actions, g_pe, dims[0],
                                vmax[0], rmean, rinv, P)
        else:
            je = _random_action(cand, ncand, 0, t, le)
        if guided and gi == 1:
            jo = _guided_action(t, so, vo, lo, mode, 1, cand, ncand, actions, g_po, dims[1],
                                vmax[1], rmean, rinv, P)
        else:
            jo = _random_action(cand, ncand, 1, t, lo)
        ae, ao = actions[je], actions[jo]
        if not joint_step_safe(g_pe, g_po, dims, P[DT], int(P[SUBSTEPS]), vmax[0], vmax[1],
                               se, ve, ae, so, vo, ao):
            return False, 0.0, 0.0
        se, ve = advance(se, ve, ae, P[DT], vmax[0])
        so, vo = advance(so, vo, ao, P[DT], vmax[1])
        accE += _features(ae, ve, P)
        accO += _features(ao, vo, P)
        seq[0, t], seq[1, t] = je, jo
        le, lo = je, jo
    qe, qo = _rewards(accE, accO, gamma, P)
    return True, qe, qo


@njit(cache=True)
def play(g_pe, g_po, dims, vmax, state, ego_seq, opp_seq, P, states):
    """Plays fixed acceleration sequences ``[N]`` from ``state [4]``, writing the states
    into ``states [N + 1, 4]``; returns ``(safe, egoism_ego, egoism_opp)`` (raw sums, the
    whole sequence played even after an unsafe step)."""
    se, ve, so, vo = state[0], state[1], state[2], state[3]
    states[0, 0], states[0, 1], states[0, 2], states[0, 3] = se, ve, so, vo
    safe, fe, fo = True, 0.0, 0.0
    for t in range(ego_seq.shape[0]):
        ae, ao = ego_seq[t], opp_seq[t]
        if not joint_step_safe(g_pe, g_po, dims, P[DT], int(P[SUBSTEPS]), vmax[0], vmax[1],
                               se, ve, ae, so, vo, ao):
            safe = False
        se, ve = advance(se, ve, ae, P[DT], vmax[0])
        so, vo = advance(so, vo, ao, P[DT], vmax[1])
        fe += _features(ae, ve, P)
        fo += _features(ao, vo, P)
        states[t + 1, 0], states[t + 1, 1], states[t + 1, 2], states[t + 1, 3] = se, ve, so, vo
    return safe, fe, fo
