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
from ..game.config import PlannerConfig
from ..game.game import GameArrays
from ..search.search import search_params
from .best_response import answer

FOLLOWER_ROUNDS = 20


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


def follower_value(g: GameArrays, cfg: PlannerConfig, plan_seq: np.ndarray) -> FollowerValue:
    """See the module docstring; ``plan_seq [M, N]``: action indices, row 0 the ego's
    plan, the others the followers' starting sequences."""
    p = search_params(cfg, agents=g.m)
    seqs = np.ascontiguousarray(plan_seq, np.int64).copy()
    states, eg, best = np.zeros((cfg.horizon + 1, g.m, 2)), np.zeros(g.m), \
        np.zeros(cfg.horizon, np.int64)
    work = np.zeros((5, g.m))
    value, converged = 0.0, False
    for r in range(FOLLOWER_ROUNDS):
        changed = False
        for who in range(1, g.m):
            keep = seqs[who].copy()
            value, _ = answer(g, seqs, who, p, states, eg, best, work)
            seqs[who] = best
            changed |= not np.array_equal(keep, best)
        if not changed:
            converged = True
            break
    acts = np.asarray(cfg.actions)
    return FollowerValue(float(value), tuple(tuple(float(x) for x in acts[s]) for s in seqs[1:]),
                         r + 1, converged, g.m == 2)
