"""A leader's plan in the M-agent game, valued against best-responding followers.

The ego (agent 0) commits to its N actions; the followers answer. With one follower that is
its exact best response (every sequence enumerated, as :mod:`planner.values.best_response`).
With more, an exact joint best response of the followers (an equilibrium of their
sub-game) would enumerate ``|A|^(N (M - 1))`` joint sequences (60 million at M = 3), so
the followers play iterated best response among themselves: each in turn answers the
others exactly, starting from the plan's own follower actions, until nobody changes
(``converged``) or ``FOLLOWER_ROUNDS`` rounds pass. Ties go to the leader, as there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..game.config import PlannerConfig
from ..game.group_game import GroupArrays
from ..search.group_rollout import play_group
from ..search.search import full_mask, search_params

FOLLOWER_ROUNDS = 20


@njit(cache=True, _nrt=False)
def _answer(g, seqs, who, p, states, eg, best):
    """Agent ``who``'s exact best sequence against the others' ``seqs [M, N]`` (``seqs``
    row ``who`` is scratch; the answer is left in ``best [N]``); ties to agent 0."""
    a, n, m = p.actions.shape[0], seqs.shape[1], g.ds.shape[0]
    top, top0, found = -1.0, -1.0, False
    for code in range(a ** n):
        c = code
        for t in range(n):
            seqs[who, t] = c % a
            c //= a
        safe = play_group(g, seqs, p, states, eg)
        total = 0.0
        for i in range(m):
            total += eg[i]
        v = g.gamma[who] * eg[who] + (1 - g.gamma[who]) * (total - eg[who]) / (m - 1) \
            if safe else 0.0
        v0 = g.gamma[0] * eg[0] + (1 - g.gamma[0]) * (total - eg[0]) / (m - 1) \
            if safe else 0.0
        if not found or v > top or (v == top and v0 > top0):
            top, top0, found = v, v0, True
            for t in range(n):
                best[t] = seqs[who, t]
    return top0


@dataclass(frozen=True)
class FollowerValue:
    """The ego's value (raw reward) against the followers' answers, the answers
    (accelerations ``[M - 1][N]``), the rounds and whether their IBR settled."""

    ego_value: float
    follower_actions: tuple
    rounds: int
    converged: bool
    exact: bool

    def to_json(self) -> dict:
        return {"ego_value_vs_best_response": round(self.ego_value, 6),
                "followers_best_response_actions": [list(a) for a in self.follower_actions],
                "best_response_rounds": self.rounds, "best_response_converged": self.converged,
                "best_response_exact": self.exact}


def follower_value(g: GroupArrays, cfg: PlannerConfig, plan_seq: np.ndarray) -> FollowerValue:
    """See the module docstring; ``plan_seq [M, N]``: action indices, row 0 the ego's
    plan, the others the followers' starting sequences."""
    p = search_params(cfg, full_mask(cfg, g.m))
    seqs = np.ascontiguousarray(plan_seq, np.int64).copy()
    states, eg, best = np.zeros((cfg.horizon + 1, g.m, 2)), np.zeros(g.m), \
        np.zeros(cfg.horizon, np.int64)
    value, converged = 0.0, False
    for r in range(FOLLOWER_ROUNDS):
        changed = False
        for who in range(1, g.m):
            keep = seqs[who].copy()
            value = _answer(g, seqs, who, p, states, eg, best)
            seqs[who] = best
            changed |= not np.array_equal(keep, best)
        if not changed:
            converged = True
            break
    acts = np.asarray(cfg.actions)
    return FollowerValue(float(value), tuple(tuple(float(x) for x in acts[s]) for s in seqs[1:]),
                         r + 1, converged, g.m == 2)
