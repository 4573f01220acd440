"""Reading a searched tree: the joint plan, its re-simulation, and per-action statistics.

**Extraction** (per layer, from the root): among the live children holding at least
``min_visit_share`` of the parent's visits, the one with the highest unbiased mean reward
``Q/C`` of the mover; if none holds that share, the most visited child. A child's mean
over a handful of visits is noise (children outside the confidence ranges are visited
rarely by design), so the share rule keeps the plan on well-visited nodes. Below the
deepest node reached this way the plan is completed with that node's best safe roll-out
(by the ego's reward), so a full N-step joint plan is always returned (a plan that is
unsafe when re-simulated is handled by :mod:`planner.search.plan`).
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from ..game.config import PlannerConfig
from ..game.dynamics import pose
from ..game.game import GameArrays, rewards
from .rollout import play
from .search import Tree, search_params
from .tree import moment_index


def extract(tree: Tree, cfg: PlannerConfig) -> tuple[np.ndarray, list]:
    """``(seq [M, N] action indices, -1 where none, visits_by_layer)``."""
    a, m = tree.arrays, tree.m
    seq = np.full((m, cfg.horizon), -1, np.int64)
    layers = []
    node = 0
    for d in range(m * cfg.horizon):
        kids = [c for c in a.child[node] if c >= 0 and not a.dead[c]]
        if not kids:
            break
        visits = np.array([a.visits[c] for c in kids])
        who = d % m
        ok = [c for c, v in zip(kids, visits) if v >= cfg.min_visit_share * a.visits[node]
              and v > 0]
        if ok:
            q = tree.q(np.array(ok))[:, who]  # the rewards of these children only
            pick = ok[max(range(len(ok)), key=lambda k: q[k] / a.visits[ok[k]])]
        else:
            pick = kids[int(np.argmax(visits))]
        others = [v for c, v in zip(kids, visits) if c != pick]
        layers.append([int(a.visits[pick]), int(max(others)) if others else 0])
        seq[who, d // m] = a.act[pick]
        node = pick
    if a.best_q[node] >= 0:
        seq = np.where(seq < 0, a.best_seq[node], seq)
    return seq, layers


def replay(g: GameArrays, cfg: PlannerConfig, seq) -> tuple[bool, np.ndarray, np.ndarray]:
    """Re-simulates a joint plan of action indices ``seq [M, N]``: ``(safe, states [N + 1,
    M, 2], rewards [M])``, each agent's reward (:func:`planner.game.rewards`, raw, not
    normalised)."""
    states, eg = np.zeros((cfg.horizon + 1, g.m, 2)), np.zeros(g.m)
    safe = play(g, np.ascontiguousarray(seq, np.int64), search_params(cfg, agents=g.m),
                states, eg, np.zeros((5, g.m)))
    return bool(safe), states, rewards(eg, g.gamma)


def positions(g: GameArrays, states: np.ndarray) -> np.ndarray:
    """World positions ``[M, N + 1, 2]`` of every agent along ``states [N + 1, M, 2]``."""
    return np.array([[pose(g.path[i], g.ds[i], s)[:2] for s in states[:, i, 0]]
                     for i in range(g.m)]).reshape(g.m, len(states), 2)


def mean_se(total: float, squares: float, n: int, pooled_var: float) -> tuple[float, float]:
    """Mean and standard error of ``n`` samples from their sum and sum of squares; the
    sample variance is shrunk towards ``pooled_var`` by one pseudo-sample (so that one
    or two roll-outs, or identical ones, do not claim zero noise)."""
    m = total / n
    ss = max(squares - n * m * m, 0.0)
    return m, math.sqrt((ss + pooled_var) / n / n)


@dataclass(frozen=True)
class ActionStats:
    """Per child action ``j`` of one node (``[A]`` each, NaN where the action is unsafe,
    untried or unvisited): ``visits``; the mean normalised egoism of ego and opponent
    (``ego``, ``opp``); their standard errors from the sums of squares (``ego_se``,
    ``opp_se``) and ``cov`` (``Cov(eg_E, eg_O) / n``); and their *split-half* errors
    ``ego_split``, ``opp_split``: half the difference between the means over the
    search's first and second halves (NaN without a split). A node's roll-outs are not
    independent draws from one law: the tree below it keeps improving, so its mean drifts
    (rarely visited children, whose subtrees stay unexplored, most), and that drift shows
    between the halves but not in the per-roll-out variance. Its noise is taken as the
    larger of the two."""

    visits: np.ndarray
    ego: np.ndarray
    opp: np.ndarray
    ego_se: np.ndarray
    opp_se: np.ndarray
    cov: np.ndarray
    ego_split: np.ndarray
    opp_split: np.ndarray

    def values(self, gamma: float) -> tuple[np.ndarray, np.ndarray]:
        """``(R [A], noise [A])``: the opponent's mean reward ``gamma eg_O + (1 - gamma)
        eg_E`` of each action for a courtesy ``gamma``, and its error (the larger of the
        standard error and the split-half error)."""
        r = gamma * self.opp + (1 - gamma) * self.ego
        var = (gamma * self.opp_se) ** 2 + ((1 - gamma) * self.ego_se) ** 2 \
            + 2 * gamma * (1 - gamma) * self.cov
        split = np.nan_to_num(gamma * self.opp_split + (1 - gamma) * self.ego_split)
        return r, np.sqrt(np.maximum(np.maximum(var, 0.0), split ** 2))

    @property
    def ego_noise(self) -> np.ndarray:
        """``[A]``: the error of ``ego`` (the larger of standard and split-half error)."""
        return np.maximum(self.ego_se, np.abs(np.nan_to_num(self.ego_split)))

    @property
    def opp_noise(self) -> np.ndarray:
        """``[A]``: the error of ``opp`` (the larger of standard and split-half error)."""
        return np.maximum(self.opp_se, np.abs(np.nan_to_num(self.opp_split)))


def visited_children(T, node: int) -> tuple[list[tuple[int, int]], int]:
    """``([(action, child)], their summed visits)`` of ``node``'s live, visited children
    in any tree with ``child``, ``dead`` and ``visits`` (none for ``node < 0`` or dead)."""
    if node < 0 or T.dead[node]:
        return [], 0
    kids = [(j, c) for j, c in enumerate(T.child[node])
            if c >= 0 and not T.dead[c] and T.visits[c] > 0]
    return kids, sum(int(T.visits[c]) for _, c in kids)


def _moments(a, c: int, who: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Node ``c``'s sums for agent ``who``: ``([eg_self, o], [eg_self^2, o^2], eg_self
    o)`` with ``o`` the others' mean egoism (at M = 2 exactly the other's sums)."""
    m = a.eg.shape[1]
    others = [j for j in range(m) if j != who]
    k = m - 1
    prod = {}
    for col, (i, j) in enumerate(moment_index(m)):
        prod[i, j] = prod[j, i] = a.eg2[c, col]
    o = sum(a.eg[c, j] for j in others) / k
    oo = sum(prod[i, j] for i in others for j in others) / (k * k)
    eo = sum(prod[who, j] for j in others) / k
    return np.array([a.eg[c, who], o]), np.array([prod[who, who], oo]), eo


def action_stats(tree: Tree, node: int, n_actions: int, who: int = 1, *,
                 split: bool = True) -> ActionStats:
    """:class:`ActionStats` of mover ``who``'s actions at ``node`` (all NaN for ``node <
    0`` or dead), in the pair's terms: ``opp`` its own mean egoism, ``ego`` the others'
    mean (at M = 2 the ego's), so that ``values(gamma)`` is its reward per action;
    ``split=False``: no split-half errors (NaN)."""
    a = tree.arrays
    out = np.full((8, n_actions), np.nan)
    kids, n_all = visited_children(a, node)
    if n_all == 0:
        return ActionStats(*out)
    mom = [(j, c, *_moments(a, c, who)) for j, c in kids]
    tot = sum(t for _, _, t, _, _ in mom)
    sq = sum(q for _, _, _, q, _ in mom)
    pooled = np.maximum(sq / n_all - (tot / n_all) ** 2, 0.0)
    m = a.eg.shape[1]
    for j, c, t, q, eo in mom:
        n = int(a.visits[c])
        mo, se_o = mean_se(t[0], q[0], n, pooled[0])
        me, se_e = mean_se(t[1], q[1], n, pooled[1])
        cov = (eo - n * me * mo) / n / n
        n1 = a.first[c, m]
        if split and 0 < n1 < n:
            raw = np.array([a.first[c, who], sum(a.first[c, k] for k in range(m)
                                                 if k != who) / (m - 1)])
            split_o, split_e = (raw / n1 - (t - raw) / (n - n1)) / 2
        else:
            split_o = split_e = np.nan
        out[:, j] = (n, me, mo, se_e, se_o, cov, split_e, split_o)
    return ActionStats(*out)


def node_after(tree: Tree, first_actions) -> int:
    """The node reached from the root by the action indices ``first_actions`` (the first
    movers' step-0 actions); -1 where the tree has no such child."""
    node = 0
    for a in first_actions:
        node = int(tree.arrays.child[node, int(a)])
        if node < 0:
            return -1
    return node
