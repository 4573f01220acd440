"""The environments others plug their planners into (issue 46): real INTERACTION scenes
(or the synthetic roundabout) as a ``gymnasium.Env`` whose other driver reacts.

Importing this package registers ``phmcts/Interaction-v0``::

    import gymnasium as gym
    import phmcts.env
    env = gym.make("phmcts/Interaction-v0", opponent="idm")
    obs, info = env.reset(seed=0)

(``gym.make("phmcts.env:phmcts/Interaction-v0")`` imports it by itself);
``parallel_env(**options)`` is the same pair as a PettingZoo ``ParallelEnv``, both
drivers agents (``players=3``: a mined group of three, :mod:`phmcts.env.group`). The command line never imports this package: gymnasium and pettingzoo
are needed only here. See docs/env.md.
"""

from gymnasium.envs.registration import register, registry
from gymnasium.wrappers import FlattenObservation

from .interaction_env import ACTION_TYPES, ROLES, TRAFFIC, VIEWS, InteractionEnv
from .parallel import InteractionParallelEnv, parallel_env

ENV_ID = "phmcts/Interaction-v0"
if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="phmcts.env.interaction_env:InteractionEnv",
             max_episode_steps=None)

__all__ = ["ENV_ID", "InteractionEnv", "InteractionParallelEnv", "parallel_env",
           "FlattenObservation", "ACTION_TYPES", "ROLES", "TRAFFIC", "VIEWS"]
