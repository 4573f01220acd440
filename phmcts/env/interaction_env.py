"""``phmcts/Interaction-v0``: a contested pair of a real (or synthetic) roundabout or
junction as a ``gymnasium.Env``, the controlled car's acceleration the action (issue 46).

**One code path.** An episode is the closed loop of ``phmcts simulate`` (the loop's own
body and :class:`planner.loop.skeleton.Stepper`), its ego driven by the action instead
of PH-MCTS: a step is one ``sim_dt`` = 0.1 s of the world, in which the other driver
(``opponent``, :data:`planner.game.config.DRIVERS`) plans or follows its rule as in
``simulate`` and the recorded traffic is replayed. The controlled car is the pair's
``ego_role`` (the leader by the start frame's rules, or the follower).

* **Action**: ``Box([-3], [2])`` m/s^2 along the path (the game's bounds; the speed is
  held in ``[0, v_max]`` as the game's dynamics hold it), or with ``action_type=
  "discrete"`` ``Discrete(6)`` over the game's own actions ``(-3, -2, -1, 0, 1, 2)``.
* **Observation**: :mod:`phmcts.env.observation` (a ``Dict``; ``FlattenObservation``
  for a ``Box``).
* **Predictor**: the PH-MCTS driver's heuristic (and the observation's modes) is the
  shipped ensemble, noisy ground truth, none, or ``predictor=`` any marginal predictor
  (:mod:`phmcts.env.predictors`: the contract, and constant velocity).
* **Reward**: the game's reward of the controlled car at ``gamma_ego`` for the step,
  ``gamma E_self + (1 - gamma) E_other`` with ``E`` the executed step's egoism
  (:func:`planner.loop.outcomes.step_egoism`): the episode's sum is the loop's
  ``ego_realised_reward``.
* **Ends**: *terminated* at a collision of the controlled car (with the other or the
  recorded traffic) or when it has cleared the conflict and reached its path's end;
  *truncated* at ``duration_s`` or where the loop ends otherwise (the other's path ends,
  a recording ends). ``info`` carries ``t``, ``collision``, ``cleared`` every step and,
  at the end, the loop's outcome (:func:`planner.loop.outcomes.pair_outcome`: rewards,
  time to clear, progress, comfort, TTC, collisions and fault).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from data.errors import DataError

from . import observation as obs_mod
from .core import PairEpisode, parse_action
from .episodes import Catalogue

ROLES = ("leader", "follower")
TRAFFIC = ("replay", "none")
VIEWS = ("predicted", "log", "none")
ACTION_TYPES = ("continuous", "discrete")


def _check(name: str, value, allowed) -> None:
    if value not in allowed:
        raise DataError(f"{name}={value!r}: choose from {', '.join(map(str, allowed))}")


class InteractionEnv(gym.Env):
    """See the module docstring; options in :meth:`__init__`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, *, data_root: str | None = None, scenario: str | None = None,
                 split: str = "val", ego_role: str = "leader", opponent: str = "ph-mcts",
                 gamma_ego: float = 0.5, gamma_opponent: float | str = 0.5,
                 traffic: str = "replay", traffic_view: str = "predicted",
                 duration_s: float = 8.0, action_type: str = "continuous",
                 prediction: bool = False, heuristic: str = "learned",
                 iterations: int = 30000, checkpoint: str | None = None, pairs: int = 30,
                 max_gap: float = 0.3, render_mode: str | None = None,
                 predictor=None) -> None:
        from planner.game.config import DRIVERS, HEURISTICS, PlannerConfig
        for name, value, allowed in (("ego_role", ego_role, ROLES),
                                     ("opponent", opponent, DRIVERS),
                                     ("traffic", traffic, TRAFFIC),
                                     ("traffic_view", traffic_view, VIEWS),
                                     ("action_type", action_type, ACTION_TYPES),
                                     ("heuristic", heuristic, HEURISTICS),
                                     ("render_mode", render_mode, (None, "rgb_array"))):
            _check(name, value, allowed)
        self._gammas = self._check_gammas(gamma_ego, gamma_opponent)
        many = pairs if isinstance(pairs, int) else len(pairs or ()) or 0
        if not (0 < duration_s <= 60 and iterations >= 1 and many >= 1):
            raise DataError("duration_s must be in (0, 60], iterations >= 1 and pairs a "
                            "count >= 1 or a list of mined pairs")
        if predictor is not None and (heuristic != "learned" or checkpoint is not None
                                      or not callable(predictor)):
            raise DataError("predictor= takes a callable (phmcts.env.predictors) and "
                            "replaces the shipped ensemble: heuristic 'learned', no checkpoint")
        if prediction and heuristic != "learned":
            raise DataError("prediction=True needs heuristic='learned' (the predictor's modes)")
        if opponent != "ph-mcts" and heuristic == "noisy-gt":
            raise DataError(f"the {opponent} driver has no plan to view noisily: "
                            "heuristic 'learned' or 'none'")
        self.options = dict(ego_role=ego_role, opponent=opponent, traffic=traffic,
                            traffic_view=traffic_view, duration_s=duration_s,
                            heuristic=heuristic, iterations=iterations,
                            checkpoint=checkpoint, prediction=prediction,
                            predictor=predictor)
        self.render_mode = render_mode
        self.cfg = PlannerConfig()
        self.catalogue = Catalogue(data_root, scenario, split, pairs, max_gap)
        lo, hi = min(self.cfg.actions), max(self.cfg.actions)
        self.action_space = (spaces.Discrete(self.cfg.n_actions) if action_type == "discrete"
                             else spaces.Box(lo, hi, shape=(1,), dtype=np.float32))
        self.observation_space = obs_mod.spaces(prediction)
        self._ep, self._done = None, False

    @staticmethod
    def _check_gammas(gamma_ego, gamma_opponent) -> tuple:
        def ok(g):
            return isinstance(g, (int, float)) and math.isfinite(g) and 0 <= g <= 1
        if not ok(gamma_ego):
            raise DataError(f"gamma_ego={gamma_ego!r}: a number in [0, 1]")
        if not (ok(gamma_opponent) or gamma_opponent == "prior"):
            raise DataError(f"gamma_opponent={gamma_opponent!r}: a number in [0, 1] or 'prior'")
        return float(gamma_ego), gamma_opponent

    # -- the episode ---------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode: ``options`` may pin it (``episode``: an index into the
        catalogue's pairs, or ``file`` and ``pair``: the file's ``pair``-th contested
        pair; ``loop_seed``: the loop's seed, as ``simulate --seed`` sets it); else it
        is drawn from ``seed``'s generator."""
        super().reset(seed=seed)
        o = self.options
        index = self.catalogue.pick(self.np_random, options)
        sim, job, heuristic = episode_job(self, options)
        self._ep = PairEpisode(self.catalogue, index, sim, heuristic, job,
                               o["traffic"] == "replay")
        self._done = self._ep.ended
        return self._observe(), self._ep.info(0) | {
            "episode": index, "pair": self._ep.setup.scene.pair.to_json() | {
                "scenario": self.catalogue.scenario},
            "gamma_ego": job["gamma_ego"], "gamma_opponent": job["gamma_opponent"]}

    def step(self, action):
        if self._ep is None:
            raise DataError("step() before reset(): call reset() first")
        if self._done:
            raise DataError("step() after the episode ended: call reset()")
        ended = self._ep.step([parse_action(action, self.action_space, self.cfg.actions)])
        reward = self._ep.reward(0, self._ep.loop.ego.gamma)
        collision = self._ep.collided(0)
        terminated = bool(collision or self._ep.finished(0))
        truncated = bool(ended and not terminated)
        self._done = terminated or truncated
        info = self._ep.info(0)
        if self._done:
            info["outcome"] = self.outcome()
        return self._observe(), reward, terminated, truncated, info

    def outcome(self) -> dict:
        """The episode's outcome so far (:func:`planner.loop.outcomes.pair_outcome`)."""
        return self._ep.outcome(self.options["opponent"] != "ph-mcts")

    def _observe(self) -> dict:
        return self._ep.observe(0, self.options["prediction"])

    def render(self):
        if self.render_mode != "rgb_array" or self._ep is None:
            return None
        return obs_mod.render(self._ep.loop, self._ep.setup.fd.road_map,
                      (self._ep.loop.ego, self._ep.loop.opponent))

    def close(self) -> None:
        self.catalogue.close()


def episode_job(env, options: dict | None, players: int = 1):
    """``(SimConfig, job, heuristic or predictor)`` of an episode of ``env`` (its ``options``, its
    ``np_random`` and gammas): the loop's seed drawn (or ``options["loop_seed"]``), the
    opponent's gamma drawn from the prior's candidates where it is ``"prior"``."""
    from planner.inference.inference import InferenceConfig
    from planner.loop.closed_loop import SimConfig
    o = env.options
    ge, go = env._gammas
    if go == "prior":  # one of the inference's candidates, uniformly
        go = float(env.np_random.choice(InferenceConfig().candidates))
    driver = "ph-mcts" if players == 2 else o["opponent"]
    sim = SimConfig(duration_s=o["duration_s"], iterations=o["iterations"],
                    belief="fixed", opponent_driver=driver)
    job = {"role": o["ego_role"], "gamma_ego": ge, "gamma_opponent": float(go),
           "seed": 0, "loop_seed": int((options or {}).get(
               "loop_seed", env.np_random.integers(1 << 30))),
           "checkpoint": o["checkpoint"],
           "traffic": o["traffic_view"] if o["traffic"] == "replay" else "none"}
    plans = driver == "ph-mcts" and players == 1
    heuristic = o["heuristic"] if plans or o["prediction"] else "none"
    if o["predictor"] is not None and heuristic == "learned":
        heuristic = o["predictor"]  # the user's predictor in the ensemble's place
    return sim, job, heuristic
