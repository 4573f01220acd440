"""Where the ego's belief reads the opponent's law of its first action: one small
interface, three sources (Algorithm 3's ``pi_ij``, :mod:`planner.inference.inference`).

A :class:`LawSource` turns the opponent's game at one step (:class:`OpponentGame`) into
a *decision* that :meth:`~planner.inference.GammaEstimator.observe` reads when the
opponent's next acceleration is seen:

* :class:`SearchAtEstimate` (the default): one search of the opponent's game at the
  current estimate; its first-move values are linear in gamma, so it serves every
  candidate (``(R [M, A], se [M, A], lambda)``).
* :class:`CandidateSearches`: one search of each live candidate's own game, all with
  the step's seed (common random numbers); ``lambda`` the posterior-weighted mean of the
  candidates'. Its belief is formed sooner, at about three times the real-time step
  (``docs/results``: *Opponent model*).
* :class:`LearnedSource`: a learned law (:class:`~planner.inference.OpponentLaw`, handed
  in by the composition root) of every candidate in one call, from the game's features
  (:func:`~planner.inference.law_features`) that :attr:`OpponentGame.features` carries.

:func:`law_source` picks the one an :class:`~planner.inference.InferenceConfig` names.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple, Protocol

import numpy as np

from ..game.config import PlannerConfig
from ..game.game import Agent
from .inference import GammaEstimator, InferenceConfig, evidence
from .law import OpponentLaw, first_move, law_decision


class OpponentGame(NamedTuple):
    """The opponent's game at one step, as the ego sees it: the ``ego`` and the
    ``opponent`` at their states (the opponent's gamma is what each source sets), the
    confidence ranges on the ego that guide the opponent's search (or None), the
    traffic the searches check at ``t_root`` (s), the step's search ``seed`` and the
    learned law's input ``features [F]`` (None where no law reads it)."""

    ego: Agent
    opponent: Agent
    cfg: PlannerConfig
    ranges: object
    obstacles: list | None
    t_root: float
    seed: int
    features: np.ndarray | None = None

    def first_move(self, gamma: float, iterations: int):
        """The :class:`~planner.search.ActionStats` of the opponent's first move in a
        search of its game with courtesy ``gamma``."""
        return first_move(self.ego, replace(self.opponent, gamma=float(gamma)), self.cfg,
                          self.ranges, iterations, self.seed, obstacles=self.obstacles,
                          t_root=self.t_root)[1]


class LawSource(Protocol):
    def decide(self, game: OpponentGame, est: GammaEstimator):
        """The decision the next observation of the opponent is read against: ``(R [M,
        A], se [M, A], lambda)`` of a search, or a :class:`~planner.inference.LawDecision`."""


@dataclass(frozen=True)
class SearchAtEstimate:
    """One search of ``iterations`` at the posterior mean serves every candidate."""

    iterations: int

    def decide(self, game: OpponentGame, est: GammaEstimator):
        return est.decision(game.first_move(est.estimate, self.iterations))


@dataclass(frozen=True)
class CandidateSearches:
    """One search of ``iterations`` per live candidate (NaN rows for pruned ones)."""

    iterations: int

    def decide(self, game: OpponentGame, est: GammaEstimator):
        m, a = len(est.gammas), game.cfg.n_actions
        values, se = np.full((m, a), np.nan), np.full((m, a), np.nan)
        lam = np.zeros(m)
        for i in np.flatnonzero(est.live):
            g = float(est.gammas[i])
            stats = game.first_move(g, self.iterations)
            values[i], se[i] = stats.values(g)
            lam[i] = evidence(stats.ego, stats.ego_noise)
        w = est.weights * est.live
        return values, se, float(w @ lam / w.sum())


@dataclass(frozen=True)
class LearnedSource:
    """The learned law of every candidate's first action in one call."""

    law: OpponentLaw

    def decide(self, game: OpponentGame, est: GammaEstimator):
        return law_decision(self.law, game.features, est.gammas, game.ego.gamma,
                            game.cfg.n_actions)


def law_source(cfg: InferenceConfig, iterations: int,
               law: OpponentLaw | None = None) -> LawSource:
    """The source ``cfg`` names (searches of ``iterations``; ``law`` required with
    ``cfg.law == "learned"`` and only there)."""
    if (cfg.law == "learned") != (law is not None):
        raise ValueError("a law is needed for the learned law source, and only there")
    if law is not None:
        return LearnedSource(law)
    return (SearchAtEstimate if cfg.searches == "estimate" else CandidateSearches)(iterations)
