"""``phmcts.env.parallel_env(**options)``: the pair as a PettingZoo ``ParallelEnv``, both
drivers agents of their own (issue 46).

The same episodes, loop and observation as :class:`phmcts.env.InteractionEnv`, with both
cars driven from outside: agent ``"leader"`` is the car the start frame's rules give the
right of way (the loop's ego, ``ego_role="leader"``), ``"follower"`` the other. Each has
its own action and observation spaces (alike) and its reward at its own gamma
(``gammas = (leader's, follower's)``; ``"prior"`` draws one per episode). The
``opponent`` option does not apply (both are agents). An episode ends for both at a
collision (terminated), for an agent when it has cleared the conflict and reached its
path's end (terminated) and for both where the loop ends (truncated, for any agent not
terminated). With ``players=3``, a mined group of three, every member an agent
(:mod:`phmcts.env.group`: its agents, spaces, rewards and options).
"""

from __future__ import annotations

import functools

import numpy as np
from pettingzoo import ParallelEnv

from data.errors import DataError

from .core import PairEpisode, parse_action
from .group import AGENTS3, GroupEpisode, group_spaces, select_groups
from .interaction_env import ACTION_TYPES, TRAFFIC, InteractionEnv, episode_job

AGENTS = ("leader", "follower")
GROUP_OPTIONS = ("data_root", "scenario", "split", "traffic", "duration_s", "action_type",
                 "groups", "render_mode")
"""What ``players=3`` takes besides ``gammas`` (no member plans, so no planner's
options)."""


def parallel_env(*, players: int = 2, **options):
    """The pair (``players=2``) or a group of three (``players=3``)."""
    if players == 3:
        return GroupParallelEnv(**options)
    if players != 2:
        raise DataError(f"players={players!r}: 2 (the pair) or 3 (a group of three)")
    return InteractionParallelEnv(**options)


class InteractionParallelEnv(ParallelEnv):
    metadata = {"name": "phmcts_interaction_v0", "render_modes": ["rgb_array"],
                "render_fps": 10}

    def __init__(self, gammas=(0.5, 0.5), **options) -> None:
        if "opponent" in options or "gamma_ego" in options or "gamma_opponent" in options:
            raise DataError("the parallel environment takes gammas=(leader, follower); "
                            "opponent, gamma_ego and gamma_opponent do not apply")
        if not (isinstance(gammas, (tuple, list)) and len(gammas) == 2):
            raise DataError("gammas must be (leader's, follower's)")
        self._env = InteractionEnv(gamma_ego=gammas[0], gamma_opponent=gammas[1],
                                   **options)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.render_mode = self._env.render_mode
        self._actions, self._predict = self._env.cfg.actions, self._env.options["prediction"]
        self._ep = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str):
        return self._env.observation_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str):
        return self._env.action_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        from gymnasium.utils import seeding
        env = self._env
        if seed is not None:
            env.np_random, _ = seeding.np_random(seed)
        index = env.catalogue.pick(env.np_random, options)
        sim, job, heuristic = episode_job(env, options, players=2)
        job["role"] = "leader"
        self._ep = PairEpisode(env.catalogue, index, sim, heuristic, job,
                               env.options["traffic"] == "replay", both=True)
        self._gam = (job["gamma_ego"], job["gamma_opponent"])
        self.agents = [] if self._ep.ended else list(AGENTS)
        infos = {a: self._ep.info(i) | {"episode": index, "gamma": self._gam[i]}
                 for i, a in enumerate(AGENTS)}
        return self._observations(), infos

    def _observations(self) -> dict:
        p = self._env.options["prediction"]
        return {a: self._ep.observe(i, p) for i, a in enumerate(AGENTS)
                if a in self.agents or not self.agents}

    def step(self, actions: dict):
        if self._ep is None:
            raise DataError("step() before reset(): call reset() first")
        if not self.agents:
            raise DataError("step() after the episode ended: call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise DataError(f"no action for {', '.join(missing)}")
        names = self.possible_agents
        acts = [parse_action(actions[a], self.action_space(a), self._actions)
                if a in self.agents else 0.0 for a in names]
        ended = self._ep.step(acts)
        live = list(self.agents)
        crash = any(self._ep.collided(i) for i in range(len(names)))
        rewards, terms, truncs, infos = {}, {}, {}, {}
        for i, a in enumerate(names):
            if a not in live:
                continue
            rewards[a] = self._ep.reward(i, self._gam[i])
            terms[a] = bool(crash or self._ep.finished(i))
            truncs[a] = bool(ended and not terms[a])
            infos[a] = self._ep.info(i)
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        obs = {a: self._ep.observe(i, self._predict) for i, a in enumerate(names) if a in live}
        if not self.agents:
            out = self._ep.outcome(False)
            for a in live:
                infos[a]["outcome"] = out
        return obs, rewards, terms, truncs, infos

    def render(self):
        if self.render_mode != "rgb_array" or self._ep is None:
            return None
        from .observation import render
        return render(self._ep.loop, self._ep.setup.fd.road_map,
                      (self._ep.loop.ego, self._ep.loop.opponent))

    def close(self) -> None:
        self._env.close()

    def state(self) -> np.ndarray:
        """The cars' ``(s, v)`` along their paths, ``[M, 2]``."""
        return self._ep.stepper.st.copy()


class GroupParallelEnv(InteractionParallelEnv):
    """``players=3``: a mined group of three (:mod:`phmcts.env.group`); ``gammas`` the
    three members' in group order; ``groups`` how many groups the episodes are drawn
    from (30)."""

    def __init__(self, gammas=(0.5, 0.5, 0.5), **options) -> None:
        from gymnasium import spaces
        from gymnasium.utils import seeding
        from planner.game.config import PlannerConfig
        bad = sorted(set(options) - set(GROUP_OPTIONS))
        if bad:
            raise DataError(f"players=3 takes {', '.join(GROUP_OPTIONS)} and gammas; not "
                            f"{', '.join(bad)} (no member plans)")
        o = {"split": "val", "traffic": "replay", "duration_s": 8.0,
             "action_type": "continuous", "groups": 30, "render_mode": None} | options
        _check_group(o, gammas)
        self._gam, self.options = tuple(float(g) for g in gammas), o
        self.cfg = PlannerConfig()
        self._actions, self._predict = self.cfg.actions, False
        lo, hi = min(self.cfg.actions), max(self.cfg.actions)
        self._space = (spaces.Discrete(self.cfg.n_actions) if o["action_type"] == "discrete"
                       else spaces.Box(lo, hi, shape=(1,), dtype=np.float32))
        self._obs_space = group_spaces()
        self.entries = select_groups(o["data_root"], o["scenario"], o["split"], o["groups"])
        self.np_random, _ = seeding.np_random(None)
        self.possible_agents, self.agents = list(AGENTS3), []
        self.render_mode, self._ep = o["render_mode"], None

    def observation_space(self, agent: str):
        return self._obs_space

    def action_space(self, agent: str):
        return self._space

    def reset(self, seed: int | None = None, options: dict | None = None):
        from gymnasium.utils import seeding
        from planner.loop.closed_loop import SimConfig
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        options = options or {}
        i = int(options.get("episode", self.np_random.integers(len(self.entries))))
        if not 0 <= i < len(self.entries):
            raise DataError(f"episode {i} is not among the {len(self.entries)} groups")
        o = self.options
        sim = SimConfig(duration_s=o["duration_s"], iterations=1, belief="fixed")
        self._ep = GroupEpisode(o["data_root"], o["scenario"], self.entries[i], self._gam,
                                sim, o["traffic"] == "replay", int(options.get(
                                    "loop_seed", self.np_random.integers(1 << 30))))
        self.agents = [] if self._ep.ended else list(AGENTS3)
        infos = {a: self._ep.info(j) | {"episode": i, "gamma": self._gam[j],
                                       "group": self.entries[i]}
                 for j, a in enumerate(AGENTS3)}
        return {a: self._ep.observe(j) for j, a in enumerate(AGENTS3)}, infos

    def render(self):
        if self.render_mode != "rgb_array" or self._ep is None:
            return None
        return self._ep.render()

    def close(self) -> None:
        self._ep = None


def _check_group(o: dict, gammas) -> None:
    """``players=3``'s options (one line each)."""
    import math
    if not (o.get("data_root") and o.get("scenario")):
        raise DataError("players=3 needs data_root and scenario (the synthetic scenes "
                        "have no group of three)")
    if not (isinstance(gammas, (tuple, list)) and len(gammas) == 3 and all(
            isinstance(g, (int, float)) and math.isfinite(g) and 0 <= g <= 1 for g in gammas)):
        raise DataError("players=3 takes gammas=(first's, second's, third's), each in [0, 1]")
    if o["traffic"] not in TRAFFIC or o["action_type"] not in ACTION_TYPES:
        raise DataError(f"traffic in {TRAFFIC}, action_type in {ACTION_TYPES}")
    if not (0 < o["duration_s"] <= 60 and isinstance(o["groups"], int) and o["groups"] >= 1):
        raise DataError("duration_s must be in (0, 60] and groups a count >= 1")
    if o["render_mode"] not in (None, "rgb_array"):
        raise DataError(f"render_mode={o['render_mode']!r}: None or 'rgb_array'")
