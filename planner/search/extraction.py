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
from ..game.game import GameArrays
from .rollout import play
from .search import Tree, search_params


def extract(tree: Tree, cfg: PlannerConfig):
    """``(ego action indices [N], opponent action indices [N], visits_by_layer)``."""
    a = tree.arrays
    q = tree.q()
    seq = np.full((2, cfg.horizon), -1, np.int64)
    layers = []
    node = 0
    for d in range(2 * cfg.horizon):
        kids = [c for c in a.child[node] if c >= 0 and not a.dead[c]]
        if not kids:
            break
        visits = np.array([a.visits[c] for c in kids])
        who = d % 2
        ok = [c for c, v in zip(kids, visits) if v >= cfg.min_visit_share * a.visits[node]
              and v > 0]
        if ok:
            pick = max(ok, key=lambda c: q[c, who] / a.visits[c])
        else:
            pick = kids[int(np.argmax(visits))]
        others = [v for c, v in zip(kids, visits) if c != pick]
        layers.append([int(a.visits[pick]), int(max(others)) if others else 0])
        seq[who, d // 2] = a.act[pick]
        node = pick
    if a.best_q[node] >= 0:
        seq = np.where(seq < 0, a.best_seq[node], seq)
    return seq[0], seq[1], layers


def replay(g: GameArrays, cfg: PlannerConfig, ego_idx, opp_idx):
    """Re-simulates a joint plan of action indices: ``(safe, states [N + 1, 4], R_ego,
    R_opp)`` with ``R`` each agent's reward ``gamma R_egoism(self) + (1 - gamma)
    R_egoism(other)`` (raw, not normalised)."""
    states = np.zeros((cfg.horizon + 1, 4))
    safe, fe, fo = play(g, np.asarray(ego_idx, np.int64), np.asarray(opp_idx, np.int64),
                        search_params(cfg), states)
    ge, go = g.gamma
    return safe, states, ge * fe + (1 - ge) * fo, go * fo + (1 - go) * fe


def positions(g: GameArrays, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``[N + 1, 2]`` of ego and opponent along a state sequence."""
    pe = np.array([pose(g.path_e, g.ds_e, s)[:2] for s in states[:, 0]])
    po = np.array([pose(g.path_o, g.ds_o, s)[:2] for s in states[:, 2]])
    return pe, po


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


def action_stats(tree: Tree, node: int, n_actions: int) -> ActionStats:
    """:class:`ActionStats` of ``node``'s children (all NaN for ``node < 0`` or dead)."""
    a = tree.arrays
    out = np.full((8, n_actions), np.nan)
    kids, n_all = visited_children(a, node)
    if n_all == 0:
        return ActionStats(*out)
    eg = sum(a.eg[c] for _, c in kids)
    eg2 = sum(a.eg2[c] for _, c in kids)
    pooled = np.maximum(eg2[:2] / n_all - (eg / n_all) ** 2, 0.0)
    for j, c in kids:
        n = int(a.visits[c])
        me, se_e = mean_se(a.eg[c, 0], a.eg2[c, 0], n, pooled[0])
        mo, se_o = mean_se(a.eg[c, 1], a.eg2[c, 1], n, pooled[1])
        cov = (a.eg2[c, 2] - n * me * mo) / n / n
        n1 = a.first[c, 2]
        if 0 < n1 < n:
            first = a.first[c, :2] / n1
            second = (a.eg[c] - a.first[c, :2]) / (n - n1)
            split = (first - second) / 2
        else:
            split = (np.nan, np.nan)
        out[:, j] = (n, me, mo, se_e, se_o, cov, *split)
    return ActionStats(*out)
