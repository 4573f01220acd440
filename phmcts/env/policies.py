"""Policies for the controlled car, the baselines of ``experiment env-baselines`` (issue 46).

Each is a callable ``policy(env, obs) -> action`` on an :class:`phmcts.env.InteractionEnv`
(unwrapped) after ``reset`` or ``step`` (``obs`` the observation they returned; a learned
policy reads it, these baselines read the loop); :data:`POLICIES` names them, and
:func:`play` drives one episode with any such callable:

* ``constant-speed``: 0 m/s^2, whatever happens (the field's simplest baseline);
* ``idm``: the IDM driver of :mod:`planner.loop.idm` driving the controlled car, yielding
  by the start frame's rules as the IDM opponent does;
* ``mcts`` and ``ph-mcts``: the project's planners as the controlled car, each step one
  search of the pair's game from the loop's state at the loop's budget (``iterations``)
  holding the other's gamma at the prior's mean (no inference), PH-MCTS guided by the
  episode's prediction of the other car (the environment's ``prediction=True``). They
  read the loop's state, not only the observation: they are the planners this project
  ships, not learned policies.
"""

from __future__ import annotations

import numpy as np

POLICIES = ("constant-speed", "idm", "mcts", "ph-mcts")
HELD_GAMMA = 0.5  # the prior's mean: the planners plan against it (no inference)


def _accel(env, a: float) -> np.ndarray:
    return np.array([a], dtype=np.float32)


def constant_speed(env, obs=None) -> np.ndarray:
    return _accel(env, 0.0)


def idm(env, obs=None) -> np.ndarray:
    """IDM for the controlled car (car 0), the other car's state its conflict's other."""
    from planner.loop.idm import IdmConfig, idm_action, pair_view
    ep = env._ep
    pair = ep.setup.scene.pair
    view = pair_view(ep.loop, 0, ep.stepper.k, ep.stepper.st, pair.leader == "ego",
                     pair.kind == "merge")
    return _accel(env, float(np.clip(idm_action(view, IdmConfig()), -3.0, 2.0)))


def planner(method: str):
    """The policy of one of the project's planners (module docstring)."""
    def act(env, obs=None) -> np.ndarray:
        from planner.game.ranges import ranges_from_prediction
        from planner.search.plan import plan
        ep = env._ep
        loop, st, k = ep.loop, ep.stepper.st, ep.stepper.k
        t = k * loop.sim.sim_dt
        e, o = loop.agents(st, HELD_GAMMA)
        ranges, guide = None, "none"
        if method == "ph-mcts":
            pred = loop.prediction(1, st, t)
            if pred is not None:
                ranges, guide = ranges_from_prediction(pred, o, loop.cfg, agent=1), "heuristic"
        p = plan([e, o], loop.cfg, method, ranges, guide, loop.sim.iterations,
                 loop.step_seed(k, 0), obstacles=loop.seen.at(k), t_root=t)
        return _accel(env, float(p.ego_actions[0]))
    return act


def policy(name: str):
    """The policy named ``name`` (:data:`POLICIES`)."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r} (choose from {', '.join(POLICIES)})")
    return {"constant-speed": constant_speed, "idm": idm}.get(name) or planner(name)


def play(env, act, options: dict | None = None) -> tuple[int, bool, dict]:
    """One episode of ``env`` (reset with ``options``) driven by ``act(env, obs)``:
    ``(steps, terminated, last info)``, the info holding the ``outcome``."""
    obs, _ = env.reset(options=options)
    steps = 0
    while True:
        obs, _, term, trunc, info = env.step(act(env, obs))
        steps += 1
        if term or trunc:
            return steps, bool(term), info
