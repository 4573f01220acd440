"""Planner configuration (validated, frozen) and its documented defaults.

Reward (paper Sec. VI): for each agent ``R_egoism = theta . sum_t [exp(-alpha a_t^2),
1 - exp(-beta v_{t+1}^2)]`` and ``R = gamma R_egoism(self) + (1 - gamma) R_egoism(other)``
(``R_courtesy`` is the other agent's egoism). Defaults:

* ``alpha = 0.1`` — comfort: a = -3 / -1 / 0 / 2 m/s^2 scores 0.41 / 0.90 / 1 / 0.67;
* ``beta = 0.02`` — progress: v = 3 / 6 / 9 / 11 m/s scores 0.16 / 0.51 / 0.80 / 0.91, so
  speed matters over the whole roundabout range and saturates near the 25 mph limit;
* ``theta = (1, 1)`` — comfort and progress weigh the same;
* ``tail_steps = 0`` — the paper's reward: nothing beyond the horizon. With ``K > 0`` the
  last step's progress counts ``1 + K`` times (the end speed held for ``K`` more steps,
  a value at the horizon): under the paper's reward a car at rest never starts again
  within the horizon (waiting scores ``N``, five steps of +1 m/s^2 ``4.787``), so a car
  held at a stop line would wait there; at ``K = N`` the same start scores ``5.375``.

Each feature is at most 1 per step, so ``R`` lies in ``[0, N * sum(theta) + K theta_p]``;
the search sees ``R`` over that bound (:attr:`PlannerConfig.reward_scale`) in ``[0, 1]`` so that the UCT constant ``c`` means the same
in every scene. ``c = 1/sqrt(2)`` (the classic UCT constant for rewards in [0, 1]), ``rho = 4.605``
(the chi-square(2) 90% quantile: each confidence range is the prediction's 90% ellipse),
``j_comf = 2 m/s^2`` per 0.5 s step (roll-outs change acceleration by at most two action
levels), collision checked every ``substep_s = 0.1`` s with boxes grown by
``collision_margin_m = 0.2`` m per side; turns taken at ``lateral_accel_mps2 = 4`` m/s^2
at most (:mod:`planner.game.curves`; ``inf`` lifts the limit).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


METHODS = ("ph-mcts", "mcts", "ibr", "ibr-converged")
# what the commands offer past two agents: ibr-converged spends the whole budget per
# agent and round, for up to 50 rounds
GROUP_METHODS = ("ph-mcts", "mcts", "ibr")
HEURISTICS = ("learned", "noisy-gt", "none")
GUIDING = ("learned", "noisy-gt")  # the heuristics that guide (not "none")
RANGE_SPACES = ("sv", "xy")
DRIVERS = ("ph-mcts", "idm", "log")
"""Who drives the other car in a closed loop: the reactive game planner at its gamma, the
Intelligent Driver Model that follows and yields by the rules but has no style
(:mod:`planner.loop.idm`, nuPlan's reactive agents), or the recorded human replayed
(nuPlan's non-reactive mode); the environment's drivers."""
PRESETS = {  # the paper's closed-loop settings: (gamma ego, gamma opponent)
    "courteous-ego": (0.2, 0.9),       # a courteous ego against an egoistic opponent
    "courteous-opponent": (0.9, 0.2),  # the reverse
    "both-egoistic": (1.0, 0.8),       # both egoistic, the ego more so
}
# the belief criterion the closed-loop results are read by: the gamma estimate within
# BELIEF_TOL of the truth from BELIEF_BY_S seconds (or earlier) to the end of the loop
BELIEF_TOL = 0.1
BELIEF_BY_S = 1.5
# A tree's arrays take about 220 bytes a node and a search adds up to one node an
# iteration, so 10,000,000 iterations need about 2.2 GB per tree; visit counts are int32.
MAX_ITERATIONS = 10_000_000
# the turns' speed limit (planner.game.curves): at most 4 m/s^2 of lateral acceleration,
# the recorded drivers' 99.9th percentile on FT's and MA's training files
# (docs/results/lateral_accel.py)
LATERAL_ACCEL_MPS2 = 4.0


@dataclass(frozen=True)
class RewardConfig:
    alpha: float = 0.1
    beta: float = 0.02
    theta: tuple[float, float] = (1.0, 1.0)
    tail_steps: float = 0.0

    def __post_init__(self) -> None:
        if not (self.alpha > 0 and self.beta > 0):
            raise ValueError("reward alpha and beta must be positive")
        if len(self.theta) != 2 or min(self.theta) < 0 or sum(self.theta) <= 0:
            raise ValueError("reward theta must be two non-negative weights, not both 0")
        if not 0 <= self.tail_steps <= 100:
            raise ValueError("reward tail_steps must be in [0, 100]")

    def progress_weights(self, horizon: int) -> np.ndarray:
        """``[N]``: the progress feature's weight at each step, ``theta_p`` and, at the
        last, ``theta_p (1 + tail_steps)``."""
        w = np.full(horizon, float(self.theta[1]))
        w[-1] = self.theta[1] * (1.0 + self.tail_steps)
        return w


@dataclass(frozen=True)
class PlannerConfig:
    actions: tuple[float, ...] = (-3.0, -2.0, -1.0, 0.0, 1.0, 2.0)
    dt: float = 0.5
    horizon: int = 5
    c: float = 0.7071
    rho: float = 4.605
    j_comf: float = 2.0
    substep_s: float = 0.1
    collision_margin_m: float = 0.2
    range_space: str = "sv"
    min_visit_share: float = 0.05
    lateral_accel_mps2: float = LATERAL_ACCEL_MPS2
    reward: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        a = np.asarray(self.actions, dtype=float)
        if len(a) < 1 or len(a) > 8 or not np.all(np.isfinite(a)) or len(set(a)) != len(a):
            raise ValueError("actions must be 1 to 8 distinct finite accelerations")
        if not (self.dt > 0 and 1 <= self.horizon <= 10):
            raise ValueError("dt must be > 0 and horizon between 1 and 10")
        if not (self.c >= 0 and self.rho > 0 and self.j_comf >= 0):
            raise ValueError("c >= 0, rho > 0 and j_comf >= 0 are required")
        if not (0 < self.substep_s <= self.dt and self.collision_margin_m >= 0):
            raise ValueError("0 < substep_s <= dt and collision_margin_m >= 0 are required")
        if self.range_space not in RANGE_SPACES:
            raise ValueError(f"range_space must be one of {', '.join(RANGE_SPACES)}")
        if not 0 <= self.min_visit_share < 1:
            raise ValueError("min_visit_share must be in [0, 1)")
        if not self.lateral_accel_mps2 > 0:  # inf: no curve speeds
            raise ValueError("lateral_accel_mps2 must be > 0 (inf: no curve speed limit)")

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def substeps(self) -> int:
        return int(np.ceil(self.dt / self.substep_s - 1e-9))

    @property
    def reward_scale(self) -> float:
        r = self.reward
        return self.horizon * float(sum(r.theta)) + r.tail_steps * float(r.theta[1])
