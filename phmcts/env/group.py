"""``parallel_env(players=3)``: a mined group of three as a PettingZoo ``ParallelEnv``
(issue 46, item 2).

The groups are the project's (:func:`phmcts.wiring.group_planning.groups_of`: three vehicles
of a file linked by mined pairs, in right-of-way order, ``simulate --agents 3``'s), taken
round-robin over the ``split``'s files of ``data_root``'s ``scenario`` (the synthetic
scenes have none: three cars there never meet). Agents ``"first"``, ``"second"`` and
``"third"`` are the group's members in that order, every one driven from outside: the
group's own closed loop (:func:`planner.loop.group_loop.start_group`, the body, record,
outcome and traffic of ``simulate --agents 3``) without its planners. Each agent:

* **acts** as in the pair's environment (``Box([-3], [2])`` m/s^2 or ``Discrete(6)``);
* **observes** ``self`` ``[8]``, ``others`` ``[2, 8]`` (the other two members in group
  order, :data:`phmcts.env.observation.CAR_FIELDS`) and ``traffic`` ``[8, 6]``, as the
  pair's observation holds them (no predictor block: no member plans);
* **is rewarded** at its own gamma (``gammas``, three): ``gamma E_i + (1 - gamma)
  mean_{j != i} E_j`` for the executed step (the group game's reward, ``o_j`` the others'
  mean egoism);
* **ends** as in the pair: all terminated at a contact of any two members, one at its
  path's end once past its interaction point, all truncated where the loop ends. The
  final ``info["outcome"]`` is each member's :func:`planner.loop.outcomes.agent_outcomes`.
"""

from __future__ import annotations

import numpy as np

from data.errors import DataError

from .core import EpisodeReads

AGENTS3 = ("first", "second", "third")


def select_groups(root: str, scenario: str, split: str, n: int) -> list[dict]:
    """Up to ``n`` mined groups of three taken round-robin over the split's files (at
    least one, else one line saying so), each ``{"file", "group"}`` plus its JSON."""
    from data.dataset import Dataset

    from ..wiring.pairs import round_robin
    from ..wiring.group_planning import groups_of
    from ..wiring.sources import load_file
    ds = Dataset.open(root)
    ds.check_scenario(scenario)
    per_file = []
    for f in ds.split_files(scenario, split):  # (round-robin: n files with a group do)
        per_file.append([{"file": f, "group": i} | g.to_json() for i, g in
                         enumerate(groups_of(load_file(root, scenario, f)))])
        if sum(map(bool, per_file)) >= n:
            break
    chosen = round_robin(per_file, n)
    if not chosen:
        raise DataError(f"no group of three in the {split} split of {scenario}")
    return chosen


class GroupEpisode(EpisodeReads):
    """An episode of a group's loop, every member driven from outside (the interface of
    :class:`phmcts.env.core.PairEpisode` over M cars)."""

    def __init__(self, root: str, scenario: str, entry: dict, gammas, sim,
                 world: bool, seed: int) -> None:
        from planner.loop.group_loop import start_group
        from planner.loop.loop_traffic import LoopTraffic

        from ..wiring.group_planning import group_agents, group_scene_of
        from ..wiring.planning import loop_traffic, planner_config
        from ..wiring.sources import load_file
        self.fd = load_file(root, scenario, entry["file"])
        gs = group_scene_of(self.fd, entry["group"])
        self.agents = group_agents(gs, list(gammas), 3)
        self.cfg, self.sim, self.gammas = planner_config(gs.agents), sim, tuple(gammas)
        self.s_ip, self.cars = [a.s_ip for a in gs.agents], self.agents
        traffic = loop_traffic("log", self.fd, gs, sim.duration_s, sim.sim_dt) if world \
            else LoopTraffic()
        self.pending = [0.0] * 3
        self.loop, self.stepper = start_group(self.agents, self.s_ip, self.cfg, sim, seed,
                                              traffic, driven=lambda k, st: self.pending)
        self.stepper.begin()

    def step(self, actions: list) -> bool:
        self.pending[:] = [float(a) for a in actions]
        return self.stepper.step()

    def reward(self, who: int, gamma: float) -> float:
        from planner.loop.outcomes import step_egoism
        e = step_egoism(np.asarray(self.stepper.actions), self.stepper.st[:, 1], self.cfg,
                        self.sim.sim_dt)
        return float(gamma * e[who] + (1 - gamma) * np.delete(e, who).mean())

    def observe(self, who: int, prediction: bool = False) -> dict:
        from planner.loop.skeleton import poses

        from . import observation as obs
        cars = obs.car_blocks(self.stepper, self.agents, self.s_ip, self.loop.outcome.owed,
                              self.sim.sim_dt)
        pose = poses(self.loop.g0, self.stepper.st)[who]
        return obs.clipped({"self": cars[who],
                            "others": np.stack([c for i, c in enumerate(cars) if i != who]),
                            "traffic": obs.world_block(self.loop, self.stepper, pose)})

    def outcome(self, styleless: bool = False) -> dict:
        """Each member's outcome, keyed by agent name."""
        from planner.loop.outcomes import agent_outcomes
        res = self.loop.rec.result(self.gammas, self.loop.outcome, self.loop.world)
        outs = agent_outcomes(res, self.agents, self.cfg, self.sim.sim_dt)
        return dict(zip(AGENTS3, outs))

    def render(self) -> np.ndarray:
        from .observation import render
        return render(self.loop, self.fd.road_map, self.agents)


def group_spaces():
    """The ``Dict`` observation space of a member (module docstring)."""
    from gymnasium import spaces as sp

    from .observation import CAR_FIELDS, CLIP, TRAFFIC_FIELDS, TRAFFIC_SLOTS
    box = lambda *shape: sp.Box(-CLIP, CLIP, shape=shape, dtype=np.float32)  # noqa: E731
    return sp.Dict({"self": box(len(CAR_FIELDS)), "others": box(2, len(CAR_FIELDS)),
                    "traffic": box(TRAFFIC_SLOTS, len(TRAFFIC_FIELDS))})
