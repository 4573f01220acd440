"""Planning the M-agent game: PH-MCTS, general MCTS and IBR; and a plan's value against
best-responding followers.

* ``ph-mcts`` / ``mcts``: one tree (:mod:`planner.search.group_mcts`), with ranges on every
  predicted agent or none. Extraction is :func:`planner.search.extract`'s rule
  with M movers: per layer the child of the highest mean reward of its mover among those
  holding ``min_visit_share`` of the parent's visits (else the most visited), completed
  below the deepest such node by its best safe roll-out.
* ``ibr``: iterative best response, the pair's budget-capped variant with M agents: every
  round each agent in turn searches its best response to the others' fixed sequences
  (the same tree, the others' layers restricted to their actions) with ``iterations //
  (M * IBR_ROUNDS)`` iterations, until a round changes nothing.

A plan's value against best-responding followers: :mod:`planner.values.group_value`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from data.traffic import vehicle_count

from ..game.config import MAX_ITERATIONS, PlannerConfig
from ..game.dynamics import pose
from ..game.group_game import GroupArrays, group_arrays, group_guide, rewards
from .group_mcts import make_group_tree, run_group
from .group_rollout import play_group
from .plan import IBR_ROUNDS, _random_sequence
from .search import full_mask, search_params
from ..game.traffic import near_vehicles

GROUP_METHODS = ("ph-mcts", "mcts", "ibr")


@dataclass(frozen=True)
class GroupPlan:
    """A joint plan of M agents: ``actions`` (M tuples of N accelerations), ``rewards
    [M]`` (raw), ``states [N + 1, M, 2]``, ``xy [M, N + 1, 2]``."""

    method: str
    heuristic: str
    iterations: int
    seed: int
    actions: tuple
    rewards: tuple
    safe: bool
    max_depth: int
    nodes: int
    visits_by_layer: list
    wall_time_s: float
    states: np.ndarray = field(repr=False)
    xy: np.ndarray = field(repr=False)
    rounds: int = 1
    traffic: int = 0
    near_ids: tuple = ()
    tree: object = field(default=None, repr=False, compare=False)  # with keep_tree

    def to_json(self) -> dict:
        return {"method": self.method, "heuristic": self.heuristic,
                "iterations": self.iterations, "seed": self.seed,
                "actions": [list(a) for a in self.actions],
                "rewards": [round(r, 6) for r in self.rewards], "safe": self.safe,
                "max_depth": self.max_depth, "nodes": self.nodes,
                "visits_by_layer": self.visits_by_layer,
                "wall_time_s": round(self.wall_time_s, 6), "rounds": self.rounds,
                "traffic": self.traffic, "traffic_near": len(self.near_ids)}


def _search(g: GroupArrays, guide, cfg: PlannerConfig, iterations: int, seed: int,
            allowed=None):
    p = search_params(cfg, full_mask(cfg, g.m) if allowed is None else allowed)
    T = make_group_tree(iterations + 2, g.m, cfg.n_actions, cfg.horizon, seed)
    T.state[0] = g.state0
    T.count[0] = 1
    t0 = time.perf_counter()
    run_group(iterations, T, g, guide, p)
    return T, time.perf_counter() - t0


def _extract(T, g: GroupArrays, cfg: PlannerConfig):
    """``(seq [M, N] action indices, -1 where none, visits_by_layer)``."""
    m = g.m
    n = int(T.count[0])
    q = rewards(T.eg[:n], g.gamma)
    seq = np.full((m, cfg.horizon), -1, np.int64)
    layers, node = [], 0
    for d in range(m * cfg.horizon):
        kids = [c for c in T.child[node] if c >= 0 and not T.dead[c]]
        if not kids:
            break
        visits = np.array([T.visits[c] for c in kids])
        who = d % m
        ok = [c for c, v in zip(kids, visits) if v > 0
              and v >= cfg.min_visit_share * T.visits[node]]
        pick = max(ok, key=lambda c: q[c, who] / T.visits[c]) if ok else \
            kids[int(np.argmax(visits))]
        others = [v for c, v in zip(kids, visits) if c != pick]
        layers.append([int(T.visits[pick]), int(max(others)) if others else 0])
        seq[who, d // m] = T.act[pick]
        node = pick
    if T.best_q[node] >= 0:
        seq = np.where(seq < 0, T.best_seq[node], seq)
    return seq, layers


def replay_group(g: GroupArrays, cfg: PlannerConfig, seq: np.ndarray):
    """``(safe, states [N + 1, M, 2], rewards [M] raw)`` of a joint plan."""
    states, eg = np.zeros((cfg.horizon + 1, g.m, 2)), np.zeros(g.m)
    safe = play_group(g, np.ascontiguousarray(seq, np.int64), search_params(
        cfg, full_mask(cfg, g.m)), states, eg)
    return safe, states, rewards(eg, g.gamma)


def _result(g, cfg, method, heuristic, seed, seq, iterations, *, depth, nodes, layers, wall,
            rounds=1) -> GroupPlan:
    seq = np.where(seq < 0, int(np.argmin(cfg.actions)), seq)
    safe, states, r = replay_group(g, cfg, seq)
    if not safe:  # no safe joint plan: everyone brakes as hard as it can
        seq = np.full_like(seq, int(np.argmin(cfg.actions)))
        _, states, r = replay_group(g, cfg, seq)
    acts = np.asarray(cfg.actions)
    xy = np.array([[pose(g.path[i], g.ds[i], s)[:2] for s in states[:, i, 0]]
                   for i in range(g.m)])
    return GroupPlan(method, heuristic, int(iterations), int(seed),
                     tuple(tuple(float(a) for a in acts[row]) for row in seq),
                     tuple(float(x) for x in r), bool(safe), int(depth), int(nodes), layers,
                     float(wall), states, xy, rounds)


def _ibr(g, cfg, iterations, seed):
    rng = np.random.default_rng(seed)
    seq = np.stack([_random_sequence(rng, cfg) for _ in range(g.m)])
    per = max(1, iterations // (g.m * IBR_ROUNDS))
    used, wall, depth, nodes = 0, 0.0, 0, 0
    guide = group_guide(None, g.m, cfg)
    for r in range(IBR_ROUNDS):
        before = seq.copy()
        for i in range(g.m):
            mask = full_mask(cfg, g.m)
            for k in range(g.m):
                if k != i:
                    mask[k] = False
                    mask[k, np.arange(cfg.horizon), seq[k]] = True
            T, w = _search(g, guide, cfg, per, seed * 1000 + g.m * r + i, mask)
            new, _ = _extract(T, g, cfg)
            seq[i] = np.where(new[i] < 0, seq[i], new[i])
            used, wall = used + int(T.count[1]), wall + w
            depth, nodes = max(depth, int(T.depth[:T.count[0]].max())), nodes + int(T.count[0])
        if np.array_equal(before, seq):
            break
    return _result(g, cfg, "ibr", "none", seed, seq, used, depth=depth, nodes=nodes, layers=[],
                   wall=wall, rounds=r + 1)


def plan_group(agents, cfg: PlannerConfig, method: str = "ph-mcts", ranges=None,
               heuristic: str = "none", iterations: int = 30000, seed: int = 0,
               *, obstacles=None, t_root: float = 0.0, keep_tree: bool = False) -> GroupPlan:
    """Plans the M-agent game of ``agents`` (right-of-way order); ``ranges``: one
    :class:`planner.game.Ranges` or None per agent (ph-mcts only); ``keep_tree``: the
    result holds the :class:`planner.search.group_mcts.GroupTree` (tree methods)."""
    if method not in GROUP_METHODS:
        raise ValueError(f"unknown group method {method!r} (choose from "
                        f"{', '.join(GROUP_METHODS)})")
    if not 1 <= iterations <= MAX_ITERATIONS:
        raise ValueError(f"iterations must be 1 to {MAX_ITERATIONS:,}, got {iterations:,}")
    g = group_arrays(list(agents), cfg, obstacles, t_root)
    seen = {"traffic": vehicle_count(obstacles or ()),
            "near_ids": near_vehicles(g.traffic, list(obstacles or ()))}
    if method == "ibr":
        res = _ibr(g, cfg, iterations, seed)
    else:
        use = ranges if method == "ph-mcts" else None
        guide = group_guide(use, g.m, cfg)
        T, wall = _search(g, guide, cfg, iterations, seed)
        seq, layers = _extract(T, g, cfg)
        n = int(T.count[0])
        res = _result(g, cfg, method, heuristic if guide.guided.any() else "none", seed, seq,
                      int(T.count[1]), depth=int(T.depth[:n].max()), nodes=n, layers=layers,
                      wall=wall)
        if keep_tree:
            seen["tree"] = T
    return replace(res, **seen)


def action_indices(cfg: PlannerConfig, actions) -> np.ndarray:
    """``[M, N]`` indices of accelerations ``actions`` (M sequences of N)."""
    try:
        return np.array([[cfg.actions.index(float(a)) for a in row] for row in actions])
    except ValueError:
        raise ValueError("a plan holds an acceleration outside the action set") from None


def member_stats(T, node: int, who: int, n_actions: int):
    """:class:`planner.search.ActionStats` of agent ``who``'s actions at ``node`` (a
    node where it moves), in the pair's terms: ``opp`` its own mean egoism, ``ego`` the
    others' mean egoism ``o``, with standard errors and covariance from the sums of
    squares (no split halves: NaN), so that ``values(gamma)`` is its reward ``gamma
    eg + (1 - gamma) o`` per action."""
    from .extraction import ActionStats, mean_se, visited_children
    out = np.full((8, n_actions), np.nan)
    kids, n_all = visited_children(T, node)
    if n_all == 0:
        return ActionStats(*out)
    tot = np.array([sum(T.eg[c, who] for _, c in kids), sum(T.oth[c, who] for _, c in kids)])
    sq = np.array([sum(T.sq[c, who, 0] for _, c in kids), sum(T.sq[c, who, 1] for _, c in kids)])
    pooled = np.maximum(sq / n_all - (tot / n_all) ** 2, 0.0)
    for j, c in kids:
        n = int(T.visits[c])
        me, se_e = mean_se(T.eg[c, who], T.sq[c, who, 0], n, pooled[0])
        mo, se_o = mean_se(T.oth[c, who], T.sq[c, who, 1], n, pooled[1])
        cov = (T.sq[c, who, 2] - n * me * mo) / n / n
        out[:, j] = (n, mo, me, se_o, se_e, cov, np.nan, np.nan)
    return ActionStats(*out)


def node_after(T, first_actions) -> int:
    """The node reached from the root by the action indices ``first_actions`` (the first
    movers' step-0 actions); -1 where the tree has no such child."""
    node = 0
    for a in first_actions:
        node = int(T.child[node, int(a)])
        if node < 0:
            return -1
    return node
