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
terminated). Not yet: ``players=3``, the group of three.
"""

from __future__ import annotations

import functools

import numpy as np
from pettingzoo import ParallelEnv

from data.errors import DataError

from .core import PairEpisode, parse_action
from .interaction_env import InteractionEnv, episode_job

AGENTS = ("leader", "follower")


def parallel_env(**options) -> "InteractionParallelEnv":
    return InteractionParallelEnv(**options)


class InteractionParallelEnv(ParallelEnv):
    metadata = {"name": "phmcts_interaction_v0", "render_modes": ["rgb_array"],
                "render_fps": 10}

    def __init__(self, gammas=(0.5, 0.5), players: int = 2, **options) -> None:
        if players != 2:
            raise DataError("players=3 (the group of three) is not built yet: players=2")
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
        acts = [parse_action(actions[a], self.action_space(a), self._env.cfg.actions)
                if a in self.agents else 0.0 for a in AGENTS]
        ended = self._ep.step(acts)
        live = list(self.agents)
        crash = any(self._ep.collided(i) for i in range(2))
        rewards, terms, truncs, infos = {}, {}, {}, {}
        for i, a in enumerate(AGENTS):
            if a not in live:
                continue
            rewards[a] = self._ep.reward(i, self._gam[i])
            terms[a] = bool(crash or self._ep.finished(i))
            truncs[a] = bool(ended and not terms[a])
            infos[a] = self._ep.info(i)
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        obs = {a: self._ep.observe(i, self._env.options["prediction"])
               for i, a in enumerate(AGENTS) if a in live}
        if not self.agents:
            out = self._ep.outcome(False)
            for a in live:
                infos[a]["outcome"] = out
        return obs, rewards, terms, truncs, infos

    def render(self):
        if self.render_mode != "rgb_array" or self._ep is None:
            return None
        from .observation import render
        return render(self._ep.loop, self._ep.setup)

    def close(self) -> None:
        self._env.close()

    def state(self) -> np.ndarray:
        """The two cars' ``(s, v)`` along their paths, ``[2, 2]``."""
        return self._ep.stepper.st.copy()
