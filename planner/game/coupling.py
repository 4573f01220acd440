"""How coupled a scene's two agents are: does the scene hold a game at all?

Each agent's egoism (comfort and progress, Sec. III-B) depends on its own actions only,
so the two agents interact only through safety (a collision, or leaving a path, scores
0 for both). The **solo optimum** of an agent is the largest egoism over its own action
sequences (``|A|^N``, staying on its path), as if the other were not there; the **joint
optimum** is the largest summed egoism ``E_E + E_O`` over the joint plans that are safe
together. Then

    interaction_gain = solo_E + solo_O - joint  >= 0,

what the other's presence costs the two together, in raw egoism (the scale of
``Plan`` rewards). It is 0 exactly when some pair of solo-optimal plans is safe
together: then every gamma gives each agent its solo plan, the tree has no trade-off
to find, and iterative best response is at its ideal. A positive gain is a scene where
somebody has to give way within the horizon.

Exact, by branch and bound in compiled code: ego sequences in decreasing solo egoism,
for each the opponent's in decreasing solo egoism, stopping as soon as the sum cannot
beat the best safe pair found (the first safe opponent answer is the best for that ego
sequence). The gain is ``None`` when no joint plan is safe.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..values.best_response import allowed, decode
from .config import PlannerConfig
from .dynamics import advance
from .game import GameArrays
from .safety import limit_after, start_limit, within_limit
from ..search.rollout import play, step_egoism
from ..search.search import search_params


@njit(cache=True, _nrt=False)
def _solo(g, agent, p, seq, out):
    """``out [A^N]``: each sequence's raw egoism of ``agent`` alone on its path (-1: past
    its limit, the path end or a stop line it has not stopped at, or an action the
    layers do not allow)."""
    a = p.actions.shape[0]
    vmax = g.vmax[agent]
    for code in range(out.shape[0]):
        decode(code, a, seq)
        out[code] = -1.0
        if not allowed(p, agent, seq):
            continue
        s, v, total = g.state0[agent, 0], g.state0[agent, 1], 0.0
        lim = start_limit(g, agent)
        for t in range(seq.shape[0]):
            a_t = p.actions[seq[t]]
            s1, v1 = advance(s, v, a_t, p.dt, vmax)
            if not within_limit(g, agent, (s, v, a_t, s1, v1), lim, p.dt, p.substeps):
                break
            s, v = s1, v1
            lim = limit_after(g, agent, lim, s, v)
            total += step_egoism(seq[t], v, t, p)
        else:
            out[code] = total


@njit(cache=True, _nrt=False)
def _joint(g, p, solo, order, scratch):
    """The largest ``eg_e + eg_o`` over jointly safe pairs (-1 if none): ``solo = (eg_e,
    eg_o)`` each agent's solo egoism per sequence, ``order = (order_e, order_o)`` the
    sequences best first, ``scratch = (seqs [2, N], states, eg, work)``
    (:func:`planner.search.rollout.play`'s)."""
    eg_e, eg_o = solo
    order_e, order_o = order
    seqs, states, eg, work = scratch
    a = p.actions.shape[0]
    best = -1.0
    for ie in range(order_e.shape[0]):
        ve = eg_e[order_e[ie]]
        if ve < 0 or ve + eg_o[order_o[0]] <= best:
            break
        decode(order_e[ie], a, seqs[0])
        for io in range(order_o.shape[0]):
            vo = eg_o[order_o[io]]
            if vo < 0 or ve + vo <= best:
                break
            decode(order_o[io], a, seqs[1])
            safe = play(g, seqs, p, states, eg, work)
            if safe:
                best = ve + vo
                break
    return best


@dataclass(frozen=True)
class Coupling:
    """Solo and joint optima (raw egoism) and their difference (see the module)."""

    solo_ego: float | None  # None: every sequence leaves the path
    solo_opponent: float | None
    joint: float | None
    interaction_gain: float | None

    def to_json(self) -> dict:
        r = (lambda x: None if x is None else round(x, 6))
        return {"solo_optimum_ego": r(self.solo_ego),
                "solo_optimum_opponent": r(self.solo_opponent),
                "joint_optimum": r(self.joint), "interaction_gain": r(self.interaction_gain)}


def coupling(g: GameArrays, cfg: PlannerConfig) -> Coupling:
    """:class:`Coupling` of the two-agent game ``g`` (its start state ``g.state0``)."""
    if g.m != 2:
        raise ValueError(f"the coupling is defined for a game of 2, not {g.m}")
    p = search_params(cfg)
    n = cfg.n_actions ** cfg.horizon
    seq = np.zeros(cfg.horizon, np.int64)
    eg = []
    for agent in range(2):
        out = np.empty(n)
        _solo(g, agent, p, seq, out)
        eg.append(out)
    order = [np.argsort(-e, kind="stable").astype(np.int64) for e in eg]
    joint = _joint(g, p, (eg[0], eg[1]), (order[0], order[1]),
                   (np.zeros((2, cfg.horizon), np.int64), np.zeros((cfg.horizon + 1, 2, 2)),
                    np.zeros(2), np.zeros((5, 2))))
    solo = [float(e.max()) if e.max() >= 0 else None for e in eg]
    if joint < 0:
        return Coupling(*solo, None, None)
    return Coupling(*solo, float(joint), max(0.0, solo[0] + solo[1] - float(joint)))
