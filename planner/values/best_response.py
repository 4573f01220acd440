"""A leader's plan valued as the Stackelberg game means it: against the follower's best
response (paper Eq. 4).

In the game the ego (the leader) commits to its ``N`` planned actions and the opponent
(the follower) answers with the action sequence that maximises *its own* reward (its
gamma) against them. The plan's value is the ego's reward (its gamma) at that answer.
The opponent actions that the ego's own tree extracted are something else: a search
of finite budget leaves them sub-optimal, and a heuristic pulls them towards the
predicted (human) behaviour, so scoring a plan against them (``Plan.ego_reward``,
*the ego's reward against its plan's own opponent actions*) can favour a plan whose
follower is assumed to cooperate.

* **Exact**: every sequence of the opponent's allowed actions (the search's layers: all
  actions by default; the jerk limit binds roll-outs only, as in the tree), ``|A|^N``
  of them (7,776 at the defaults), is played out in compiled code.
* **Safety as in the search**: a colliding or off-path pair scores 0 for both, so an
  ego plan that every answer collides with is worth 0.
* **Ties** in the follower's reward are broken in the leader's favour (the *strong*
  Stackelberg equilibrium), then by the first sequence in index order.
* Rewards are raw, on the scale of ``Plan.ego_reward``:
  ``gamma R_egoism(self) + (1 - gamma) R_egoism(other)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


from ..game.config import PlannerConfig
from ..game.game import Agent, GameArrays, game_arrays
from ..search.rollout import agent_reward, play
from ..search.search import search_params


@njit(cache=True, _nrt=False)
def decode(code, a, seq):
    """Writes action sequence number ``code`` into ``seq [N]``: step ``t``'s action index
    is digit ``t`` of ``code`` in base ``a`` (the number of actions)."""
    for t in range(seq.shape[0]):
        seq[t] = code % a
        code //= a


@njit(cache=True, _nrt=False)
def allowed(p, agent, seq):
    """Whether every action of ``seq [N]`` is allowed on ``agent``'s layers."""
    for t in range(seq.shape[0]):
        if not p.allowed[agent, t, seq[t]]:
            return False
    return True


@njit(cache=True, _nrt=False)
def answer(g, seqs, who, p, states, eg, best, work):
    """Agent ``who``'s exact best sequence against the others' ``seqs [M, N]`` (row
    ``who`` is scratch; the answer is left in ``best [N]``; ``states``, ``eg``, ``work``:
    :func:`planner.search.rollout.play`'s scratch). Ties go to agent 0 (the leader), then
    to the first sequence in index order. Returns ``(agent 0's value, who's value)``;
    an unsafe joint plan is worth 0 to both."""
    a, n = p.actions.shape[0], seqs.shape[1]
    top, top0, found = -1.0, -1.0, False
    for code in range(a ** n):
        decode(code, a, seqs[who])
        if not allowed(p, who, seqs[who]):
            continue
        safe = play(g, seqs, p, states, eg, work)
        v = agent_reward(g.gamma, eg, who, len(p.agents)) if safe else 0.0
        v0 = agent_reward(g.gamma, eg, 0, len(p.agents)) if safe else 0.0
        if not found or v > top or (v == top and v0 > top0):
            top, top0, found = v, v0, True
            for t in range(n):
                best[t] = seqs[who, t]
    return top0, top


@dataclass(frozen=True)
class BestResponse:
    """The follower's best answer to a plan and the plan's value against it."""

    ego_value: float  # the ego's reward (its gamma) against the answer
    opponent_value: float  # the opponent's reward (its gamma): its best
    opponent_actions: tuple  # the answer's accelerations [N]

    def to_json(self) -> dict:
        return {"ego_value_vs_best_response": round(self.ego_value, 6),
                "opponent_best_response_value": round(self.opponent_value, 6),
                "opponent_best_response_actions": list(self.opponent_actions)}


def best_response(g: GameArrays, cfg: PlannerConfig, ego_idx) -> BestResponse:
    """The opponent's exact best response to the ego's action indices ``ego_idx [N]`` in
    the two-agent game ``g``."""
    e = np.asarray(ego_idx, np.int64)
    if e.shape != (cfg.horizon,) or e.min() < 0 or e.max() >= cfg.n_actions:
        raise ValueError(f"the ego's plan needs {cfg.horizon} action indices")
    if g.m != 2:
        raise ValueError(f"the best response of one follower needs a game of 2, not {g.m}")
    seqs = np.stack([e, np.zeros(cfg.horizon, np.int64)])
    best = np.zeros(cfg.horizon, np.int64)
    ve, vo = answer(g, seqs, 1, search_params(cfg), np.zeros((cfg.horizon + 1, 2, 2)),
                    np.zeros(2), best, np.zeros((5, 2)))
    acts = np.asarray(cfg.actions)
    return BestResponse(float(ve), float(vo), tuple(float(x) for x in acts[best]))


def stackelberg_value(ego: Agent, opponent: Agent, cfg: PlannerConfig,
                      ego_actions, obstacles=None, t_root: float = 0.0) -> BestResponse:
    """:func:`best_response` to the ego's accelerations ``ego_actions [N]`` (values of
    ``cfg.actions``) in the game of the two agents (amid ``obstacles``, as in
    :func:`planner.game.game_arrays`)."""
    try:
        idx = [cfg.actions.index(float(a)) for a in ego_actions]
    except ValueError:
        raise ValueError("the ego's plan holds an acceleration outside the action set")
    return best_response(game_arrays([ego, opponent], cfg, obstacles, t_root), cfg, idx)
