"""Planning methods behind one call: PH-MCTS, general MCTS and iterative best response.

* ``ph-mcts``: the joint game tree guided by confidence ranges (``ranges``); with no
  ranges it is general MCTS.
* ``mcts``: the joint game tree without a heuristic (the paper's first baseline).
* ``ibr``: alternating optimisation / iterative best response (paper Sec. VI-A-1, the
  second baseline). Both agents start from random jerk-feasible sequences (from the
  seed); each round searches the ego's best response to the opponent's fixed sequence in
  its own tree (the same compiled search with the opponent's layers restricted to its
  fixed action), then the opponent's best response to the ego's new sequence, until a
  round changes neither sequence or :data:`IBR_ROUNDS` rounds are done. Budget
  accounting: every best-response search gets ``iterations // (2 * IBR_ROUNDS)``
  iterations, so this budget-capped IBR never spends more than the joint methods;
  ``iterations`` in its result is what it used.
* ``ibr-converged``: IBR as the paper runs it ("until both agents have converged",
  Sec. VI-A-1): every best-response search gets the whole ``iterations`` and the same
  seed in every round, so each agent's best response is a fixed function of the other's
  sequence; rounds go on until a round changes neither sequence (a fixed point:
  ``converged``), a joint pair seen before comes back (a cycle of those functions: not
  converged, the last pair returned) or :data:`IBR_MAX_ROUNDS` rounds are done.
  ``iterations`` in its result is the total over all its searches, which the paper
  leaves out of its budget axis ("we only draw the reward of the final trajectory").

Both IBR variants report ``rounds`` and ``converged``; the tree methods 1 and ``None``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from data.traffic import vehicle_count

from ..game.config import METHODS, PlannerConfig
from ..game.game import Agent, GameArrays, Ranges, game_arrays
from .extraction import extract, positions, replay
from .search import Tree, full_mask, search
from ..game.traffic import near_vehicles

IBR_ROUNDS = 5
IBR_MAX_ROUNDS = 50


@dataclass(frozen=True)
class PlanResult:
    """A joint plan: accelerations ``[N]`` of both agents, rewards (each agent's ``R``),
    the re-simulated states ``[N + 1, 4]`` (sE, vE, sO, vO) and world positions."""

    method: str
    heuristic: str
    iterations: int
    seed: int
    ego_actions: tuple
    opponent_actions: tuple
    ego_reward: float
    opponent_reward: float
    safe: bool
    max_depth: int
    nodes: int
    visits_by_layer: list
    wall_time_s: float
    states: np.ndarray = field(repr=False)
    ego_xy: np.ndarray = field(repr=False)
    opponent_xy: np.ndarray = field(repr=False)
    rounds: int = 1
    converged: bool | None = None
    traffic: int = 0
    traffic_near: int = 0
    near_ids: tuple = field(default=(), repr=False)
    tree: object = field(default=None, repr=False, compare=False)  # with keep_tree

    def to_json(self) -> dict:
        return {"method": self.method, "heuristic": self.heuristic,
                "iterations": self.iterations, "seed": self.seed,
                "ego_actions": list(self.ego_actions),
                "opponent_actions": list(self.opponent_actions),
                "ego_reward": round(self.ego_reward, 6),
                "opponent_reward": round(self.opponent_reward, 6), "safe": self.safe,
                "max_depth": self.max_depth, "nodes": self.nodes,
                "visits_by_layer": self.visits_by_layer,
                "wall_time_s": round(self.wall_time_s, 6), "rounds": self.rounds,
                "converged": self.converged, "traffic": self.traffic,
                "traffic_near": self.traffic_near}


def _result(g, cfg, method, heuristic, seed, e_idx, o_idx, iterations, *, depth, nodes, layers,
            wall) -> PlanResult:
    safe, states, re, ro = replay(g, cfg, e_idx, o_idx)
    if not safe:  # no safe joint plan: both brake as hard as they can
        brake = np.full(cfg.horizon, int(np.argmin(cfg.actions)))
        e_idx, o_idx = brake, brake
        _, states, re, ro = replay(g, cfg, e_idx, o_idx)
    acts = np.asarray(cfg.actions)
    pe, po = positions(g, states)
    return PlanResult(method, heuristic, int(iterations), int(seed),
                      tuple(float(a) for a in acts[e_idx]),
                      tuple(float(a) for a in acts[o_idx]), float(re), float(ro), bool(safe),
                      int(depth), int(nodes), layers, float(wall), states, pe, po)


def _from_tree(g, cfg, method, heuristic, seed, tree: Tree) -> PlanResult:
    e, o, layers = extract(tree, cfg)
    e = np.where(e < 0, int(np.argmin(cfg.actions)), e)
    o = np.where(o < 0, int(np.argmin(cfg.actions)), o)
    return _result(g, cfg, method, heuristic, seed, e, o, tree.iterations,
                   depth=tree.max_depth, nodes=tree.nodes, layers=layers, wall=tree.wall_s)


def _random_sequence(rng: np.random.Generator, cfg: PlannerConfig) -> np.ndarray:
    acts = np.asarray(cfg.actions)
    seq = [int(rng.integers(cfg.n_actions))]
    for _ in range(cfg.horizon - 1):
        ok = np.flatnonzero(np.abs(acts - acts[seq[-1]]) <= cfg.j_comf + 1e-9)
        seq.append(int(rng.choice(ok)))
    return np.array(seq)


def _fixed(cfg: PlannerConfig, agent: int, seq: np.ndarray) -> np.ndarray:
    mask = full_mask(cfg)
    mask[agent] = False
    mask[agent, np.arange(cfg.horizon), seq] = True
    return mask


def _ibr(g: GameArrays, cfg: PlannerConfig, iterations: int, seed: int,
         converge: bool = False) -> PlanResult:
    rng = np.random.default_rng(seed)
    ue, uo = _random_sequence(rng, cfg), _random_sequence(rng, cfg)
    per = iterations if converge else max(1, iterations // (2 * IBR_ROUNDS))
    used, wall, depth, nodes, seen = 0, 0.0, 0, 0, set()
    done = False
    for r in range(IBR_MAX_ROUNDS if converge else IBR_ROUNDS):
        seen.add((tuple(ue), tuple(uo)))
        k = 0 if converge else r  # converged: the same seeds every round (see above)
        tree = search(g, None, cfg, per, seed * 1000 + 2 * k, allowed=_fixed(cfg, 1, uo))
        new_e = extract(tree, cfg)[0]
        used, wall = used + tree.iterations, wall + tree.wall_s
        new_e = np.where(new_e < 0, ue, new_e)
        tree = search(g, None, cfg, per, seed * 1000 + 2 * k + 1, allowed=_fixed(cfg, 0, new_e))
        new_o = extract(tree, cfg)[1]
        new_o = np.where(new_o < 0, uo, new_o)
        used, wall = used + tree.iterations, wall + tree.wall_s
        depth, nodes = max(depth, tree.max_depth), nodes + tree.nodes
        done = np.array_equal(new_e, ue) and np.array_equal(new_o, uo)
        ue, uo = new_e, new_o
        if done or (converge and (tuple(ue), tuple(uo)) in seen):
            break
    method = "ibr-converged" if converge else "ibr"
    res = _result(g, cfg, method, "none", seed, ue, uo, used, depth=depth, nodes=nodes,
                  layers=[], wall=wall)
    return replace(res, rounds=r + 1, converged=bool(done))


def plan(ego: Agent, opponent: Agent, cfg: PlannerConfig, method: str = "ph-mcts",
         ranges: Ranges | None = None, heuristic: str = "none", iterations: int | None = 30000,
         seed: int = 0, *, time_budget_s: float | None = None,
         keep_tree: bool = False, obstacles=None, t_root: float = 0.0) -> PlanResult:
    """Plans one joint step sequence; ``keep_tree``: the result holds the joint tree in
    ``tree`` (``None`` for IBR, whose trees are per agent); ``obstacles``: non-reactive
    traffic both agents' safety checks include (:class:`data.traffic.Obstacle`, on a
    clock reading ``t_root`` now; :mod:`planner.game.traffic`)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    g = game_arrays(ego, opponent, cfg, obstacles, t_root)
    near = near_vehicles(g.traffic, list(obstacles or ()))
    seen = {"traffic": vehicle_count(obstacles or ()), "traffic_near": len(near),
            "near_ids": near}
    if method.startswith("ibr"):
        if iterations is None:
            raise ValueError(f"{method} needs an iteration budget")
        res = _ibr(g, cfg, iterations, seed, converge=method == "ibr-converged")
        return replace(res, **seen)
    use = ranges if method == "ph-mcts" and ranges is not None and ranges.k else None
    tree = search(g, use, cfg, iterations, seed, time_budget_s=time_budget_s)
    res = replace(_from_tree(g, cfg, method, heuristic if use is not None else "none", seed,
                             tree), **seen)
    return replace(res, tree=tree) if keep_tree else res
