"""One episode of a pair, driven from outside: what the Gymnasium and the PettingZoo
environments share (issue 46).

:class:`PairEpisode` holds the loop (:func:`planner.loop.closed_loop.start_loop`) and its
:class:`planner.loop.skeleton.Stepper`; the cars it drives from outside take the actions
set by :meth:`PairEpisode.step` (car 0 the loop's ego, car 1 its opponent). Rewards,
collisions, clearing and the outcome are read from the loop itself, so that they are
the figures ``simulate`` reports.
"""

from __future__ import annotations

import math

import numpy as np

from data.errors import DataError

from . import observation as obs_mod
from .episodes import start


def parse_action(action, space, actions: tuple) -> float:
    """The acceleration (m/s^2) an action of ``space`` (a ``Box([lo], [hi])`` or
    ``Discrete(len(actions))``) stands for; one :class:`DataError` line otherwise."""
    from gymnasium import spaces
    if isinstance(space, spaces.Discrete):
        a = np.asarray(action)
        if a.shape not in ((), (1,)) or not np.issubdtype(a.dtype, np.integer) \
                or not 0 <= int(a.reshape(-1)[0]) < space.n:
            raise DataError(f"action {action!r} is not in Discrete({space.n})")
        return float(actions[int(a.reshape(-1)[0])])
    lo, hi = float(space.low[0]), float(space.high[0])
    try:
        a = np.asarray(action, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        a = np.full(2, np.nan)  # (not a number at all: refused below)
    if a.shape != (1,) or not math.isfinite(a[0]) or not lo - 1e-6 <= a[0] <= hi + 1e-6:
        raise DataError(f"action {action!r} is not a finite acceleration in "
                        f"[{lo:g}, {hi:g}] m/s^2 (shape (1,))")
    return float(a[0])


class EpisodeReads:
    """What an episode reads of its loop for every car it drives (the pair's and the
    group's alike): ``loop``, ``stepper``, ``sim``, the cars ``cars`` and their
    interaction points ``s_ip``."""

    @property
    def ended(self) -> bool:
        """Whether the loop has ended (its duration, a path's or a recording's end)."""
        return self.stepper.done

    def collided(self, who: int) -> bool:
        """Car ``who`` in contact with another planned car or with the recorded traffic."""
        return bool(self.loop.outcome.collision
                    or any(a == who for a, _ in self.loop.world.hits))

    def cleared(self, who: int) -> bool:
        return float(self.stepper.st[who, 0]) - 0.5 * self.cars[who].length >= self.s_ip[who]

    def finished(self, who: int) -> bool:
        """Car ``who`` has cleared the conflict and reached its path's end."""
        return self.cleared(who) and \
            float(self.stepper.st[who, 0]) >= self.cars[who].path.length - 1

    def info(self, who: int) -> dict:
        k = self.stepper.k
        return {"t": round(k * self.sim.sim_dt, 3), "step": k,
                "collision": self.collided(who), "cleared": self.cleared(who)}


class PairEpisode(EpisodeReads):
    """An episode of the pair's loop whose car 0 (and, with ``both``, car 1) is driven
    from outside; see the module docstring."""

    def __init__(self, catalogue, index: int, sim, heuristic, job: dict, world: bool,
                 both: bool = False) -> None:
        self.pending = [0.0, 0.0]
        other = (lambda k, st: self.pending[1]) if both else None
        self.setup, self.loop, self.stepper = start(
            catalogue, index, sim, heuristic, job, world, lambda k, st: self.pending[0],
            opponent_policy=other)
        self.sim, self.cfg = sim, self.setup.cfg
        self.cars, self.s_ip = (self.loop.ego, self.loop.opponent), self.loop.s_ip
        self.stepper.begin()

    def step(self, actions: list) -> bool:
        """One 0.1 s step with the given accelerations of the cars driven from outside;
        whether the loop has ended."""
        self.pending[:len(actions)] = [float(a) for a in actions]
        return self.stepper.step()

    def reward(self, who: int, gamma: float) -> float:
        """The game's reward of car ``who`` at ``gamma`` for the last step."""
        from planner.loop.outcomes import step_egoism
        e = step_egoism(np.asarray(self.stepper.actions[:2]), self.stepper.st[:2, 1],
                        self.cfg, self.sim.sim_dt)
        return float(gamma * e[who] + (1 - gamma) * e[1 - who])

    def observe(self, who: int, prediction: bool) -> dict:
        return obs_mod.observe(self.loop, self.stepper, prediction, who)

    def outcome(self, styleless: bool) -> dict:
        """The loop's outcome so far (:func:`planner.loop.outcomes.pair_outcome`);
        ``styleless``: the other driver has no gamma, so no reward at one."""
        from planner.loop.closed_loop import result_of
        from planner.loop.outcomes import pair_outcome
        out = pair_outcome(result_of(self.loop), self.setup.agents, self.cfg,
                           self.sim.sim_dt)
        if styleless:
            out["opponent_realised_reward"] = None
        return out
