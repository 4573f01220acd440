"""Planning methods behind one call, for the game of M agents (M = 2: the paper's pair):
PH-MCTS, general MCTS and iterative best response.

* ``ph-mcts``: the joint game tree guided by confidence ranges (``ranges``: about one
  agent, or one entry per agent, :func:`planner.search.search.guide_arrays`); with no
  ranges it is general MCTS.
* ``mcts``: the joint game tree without a heuristic (the paper's first baseline).
* ``ibr``: alternating optimisation / iterative best response (paper Sec. VI-A-1, the
  second baseline). Every agent starts from a random jerk-feasible sequence (from the
  seed); each round every agent in turn searches its best response to the others' fixed
  sequences (the same compiled search with the others' layers restricted to their fixed
  actions), until a round changes no sequence or :data:`IBR_ROUNDS` rounds are done.
  Budget accounting: every best-response search gets ``iterations // (M * IBR_ROUNDS)``
  iterations, so this budget-capped IBR never spends more than the joint methods;
  ``iterations`` in its result is what it used.
* ``ibr-converged``: IBR as the paper runs it ("until both agents have converged",
  Sec. VI-A-1): every best-response search gets the whole ``iterations`` and the same
  seed in every round, so each agent's best response is a fixed function of the other's
  sequence; rounds go on until a round changes neither sequence (a fixed point:
  ``converged``), a joint plan seen before comes back (a cycle of those functions: not
  converged, the last pair returned) or :data:`IBR_MAX_ROUNDS` rounds are done.
  ``iterations`` in its result is the total over all its searches, which the paper
  leaves out of its budget axis ("we only draw the reward of the final trajectory").

Both IBR variants report ``rounds`` and ``converged``; the tree methods 1 and ``None``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from data.traffic import vehicle_count

from ..game.config import METHODS, PlannerConfig
from ..game.game import Agent, GameArrays, game_arrays
from ..game.ranges import Ranges
from ..game.traffic import near_vehicles
from .extraction import extract, positions, replay
from .search import Heuristic, Tree, full_mask, search

IBR_ROUNDS = 5
IBR_MAX_ROUNDS = 50


@dataclass(frozen=True)
class Plan:
    """A joint plan of M agents: ``actions`` (M tuples of N accelerations), ``rewards``
    (each agent's raw ``R``), the re-simulated ``states [N + 1, M, 2]`` (s, v) and world
    positions ``xy [M, N + 1, 2]``. At M = 2 the paper's names read agent 0 as the ego
    and agent 1 as the opponent (``ego_actions``, ``opponent_reward``, ...)."""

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
    converged: bool | None = None
    traffic: int = 0
    near_ids: tuple = field(default=(), repr=False)
    tree: object = field(default=None, repr=False, compare=False)  # with keep_tree

    @property
    def m(self) -> int:
        return len(self.actions)

    @property
    def traffic_near(self) -> int:
        return len(self.near_ids)

    @property
    def ego_actions(self) -> tuple:
        return self.actions[0]

    @property
    def opponent_actions(self) -> tuple:
        return self.actions[1]

    @property
    def ego_reward(self) -> float:
        return self.rewards[0]

    @property
    def opponent_reward(self) -> float:
        return self.rewards[1]

    @property
    def ego_xy(self) -> np.ndarray:
        return self.xy[0]

    @property
    def opponent_xy(self) -> np.ndarray:
        return self.xy[1]

    def to_json(self) -> dict:
        """The plan's figures: at M = 2 under the pair's keys (``ego_actions``,
        ``opponent_reward``, ...), else ``actions`` and ``rewards`` per agent."""
        if self.m == 2:
            agents = {"ego_actions": list(self.actions[0]),
                      "opponent_actions": list(self.actions[1]),
                      "ego_reward": round(self.rewards[0], 6),
                      "opponent_reward": round(self.rewards[1], 6)}
        else:
            agents = {"actions": [list(a) for a in self.actions],
                      "rewards": [round(r, 6) for r in self.rewards]}
        return {"method": self.method, "heuristic": self.heuristic,
                "iterations": self.iterations, "seed": self.seed, **agents,
                "safe": self.safe, "max_depth": self.max_depth, "nodes": self.nodes,
                "visits_by_layer": self.visits_by_layer,
                "wall_time_s": round(self.wall_time_s, 6), "rounds": self.rounds,
                "converged": self.converged, "traffic": self.traffic,
                "traffic_near": self.traffic_near}


def _result(g: GameArrays, cfg: PlannerConfig, method: str, heuristic: str, seed: int,
            seq: np.ndarray, iterations: int, *, depth, nodes, layers, wall) -> Plan:
    """The plan of action indices ``seq [M, N]`` (-1: none, braking), re-simulated."""
    brake = int(np.argmin(cfg.actions))
    seq = np.where(seq < 0, brake, seq)
    safe, states, r = replay(g, cfg, seq)
    if not safe:  # no safe joint plan: everyone brakes as hard as it can
        seq = np.full_like(seq, brake)
        _, states, r = replay(g, cfg, seq)
    acts = np.asarray(cfg.actions)
    return Plan(method, heuristic, int(iterations), int(seed),
                tuple(tuple(float(a) for a in acts[row]) for row in seq),
                tuple(float(x) for x in r), bool(safe), int(depth), int(nodes), layers,
                float(wall), states, positions(g, states))


def _from_tree(g, cfg, method, heuristic, seed, tree: Tree) -> Plan:
    seq, layers = extract(tree, cfg)
    return _result(g, cfg, method, heuristic, seed, seq, tree.iterations,
                   depth=tree.max_depth, nodes=tree.nodes, layers=layers, wall=tree.wall_s)


def _random_sequence(rng: np.random.Generator, cfg: PlannerConfig) -> np.ndarray:
    acts = np.asarray(cfg.actions)
    seq = [int(rng.integers(cfg.n_actions))]
    for _ in range(cfg.horizon - 1):
        ok = np.flatnonzero(np.abs(acts - acts[seq[-1]]) <= cfg.j_comf + 1e-9)
        seq.append(int(rng.choice(ok)))
    return np.array(seq)


def _others_fixed(cfg: PlannerConfig, seq: np.ndarray, who: int) -> np.ndarray:
    """The layer mask ``[M, N, A]`` where every agent but ``who`` plays ``seq``."""
    m = seq.shape[0]
    mask = full_mask(cfg, m)
    for k in range(m):
        if k != who:
            mask[k] = False
            mask[k, np.arange(cfg.horizon), seq[k]] = True
    return mask


def _ibr(g: GameArrays, cfg: PlannerConfig, iterations: int, seed: int,
         converge: bool = False) -> Plan:
    rng = np.random.default_rng(seed)
    seq = np.stack([_random_sequence(rng, cfg) for _ in range(g.m)])
    per = iterations if converge else max(1, iterations // (g.m * IBR_ROUNDS))
    used, wall, depth, nodes, seen = 0, 0.0, 0, 0, set()
    done = False
    for r in range(IBR_MAX_ROUNDS if converge else IBR_ROUNDS):
        seen.add(seq.tobytes())
        before = seq.copy()
        k = 0 if converge else r  # converged: the same seeds every round (see above)
        for i in range(g.m):
            tree = search(g, None, cfg, per, seed * 1000 + g.m * k + i,
                          allowed=_others_fixed(cfg, seq, i))
            new = extract(tree, cfg)[0][i]
            seq[i] = np.where(new < 0, seq[i], new)
            used, wall = used + tree.iterations, wall + tree.wall_s
            depth, nodes = max(depth, tree.max_depth), nodes + tree.nodes
        done = np.array_equal(before, seq)
        if done or (converge and seq.tobytes() in seen):
            break
    method = "ibr-converged" if converge else "ibr"
    res = _result(g, cfg, method, "none", seed, seq, used, depth=depth, nodes=nodes,
                  layers=[], wall=wall)
    return replace(res, rounds=r + 1, converged=bool(done))


def plan(agents: Sequence[Agent], cfg: PlannerConfig, method: str = "ph-mcts",
         ranges: Heuristic = None, heuristic: str = "none", iterations: int | None = 30000,
         seed: int = 0, *, time_budget_s: float | None = None, keep_tree: bool = False,
         obstacles=None, t_root: float = 0.0) -> Plan:
    """Plans one joint step sequence of ``agents`` (right-of-way order; two: ego and
    opponent); ``ranges``: the heuristic (ph-mcts only); ``keep_tree``: the result holds
    the joint tree in ``tree`` (``None`` for IBR, whose trees are per agent);
    ``obstacles``: non-reactive traffic every agent's safety checks include
    (:class:`data.traffic.Obstacle`, on a clock reading ``t_root`` now;
    :mod:`planner.game.traffic`)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    g = game_arrays(agents, cfg, obstacles, t_root)
    seen = {"traffic": vehicle_count(obstacles or ()),
            "near_ids": near_vehicles(g.traffic, list(obstacles or ()))}
    if method.startswith("ibr"):
        if iterations is None:
            raise ValueError(f"{method} needs an iteration budget")
        res = _ibr(g, cfg, iterations, seed, converge=method == "ibr-converged")
        return replace(res, **seen)
    use = ranges if method == "ph-mcts" and _any_ranges(ranges) else None
    tree = search(g, use, cfg, iterations, seed, time_budget_s=time_budget_s)
    res = replace(_from_tree(g, cfg, method, heuristic if use is not None else "none", seed,
                             tree), **seen)
    return replace(res, tree=tree) if keep_tree else res


def _any_ranges(ranges: Heuristic) -> bool:
    if ranges is None:
        return False
    if isinstance(ranges, Ranges):
        return ranges.k > 0
    return any(r is not None and r.k for r in ranges)


def action_indices(cfg: PlannerConfig, actions) -> np.ndarray:
    """``[M, N]`` indices of accelerations ``actions`` (M sequences of N)."""
    try:
        return np.array([[cfg.actions.index(float(a)) for a in row] for row in actions])
    except ValueError:
        raise ValueError("a plan holds an acceleration outside the action set") from None
