"""Joint prediction of a whole case on the multi-agent track's protocol (issue 47): the
cases (:func:`data.cases.cut_cases`) of a split, every agent's learned marginal at the
case's present frame, and the joint predictors built from them, each giving six joint
modes ``[6, N, 30, 2]`` scored by :mod:`data.multi_agent_metrics`.

* ``product``: the six most probable joint modes of the product of the marginals
  (:func:`data.joint_select.product_top`);
* ``cover_only``: six joint modes that cover the product's law (the pair protocol's
  covering selection over ``N`` agents, :func:`data.joint_select.cover_choices`);
* ``learned``: the learned joint predictor's six scene-level modes over the same
  marginals, anchored on the cover's (:mod:`models.joint_net`); several heads (an
  ensemble) give the six that cover their pooled modes;
* ``game``: the game's law and safety over the product's drawn joint modes, covered;
  ``game_rescored``: the learned modes with those the game finds unsafe replaced
  (:mod:`planner.joint.rescore`); ``game_pooled``: six of the learned heads' pooled
  modes chosen by the game's law and safety instead of the heads' law; ``game_pairs``:
  the learned modes with the case's interacting pairs' trajectories the pair game's
  (:mod:`planner.joint.case_pairs`);
* ``game_taught``: the learned joint predictor's design with the game's readings of the
  marginal modes among its inputs, trained so (:mod:`models.joint_net`).

Nothing after the present frame decides an input: the marginals read the recorded past
only, the interesting agent is the present's (:func:`data.cases.most_interactive`) and
the futures are scored only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from data.cases import Case
from data.joint_select import Marginals, joint_of, pooled, pooled_cover

_JOINT: dict = {}


def case_marginals(fd, case: Case, checkpoint=None, index=None) -> Marginals:
    """The ensemble's :class:`data.joint_select.Marginals` of the case's agents at its
    present (one batch; ``[N, 6, 30, 2]``, the first 3 s; the members' encodings ``[N,
    M d]`` the context); ``index``: a
    :func:`models.features.frame_index` of the file, reused across its cases."""
    from models.features import samples_at

    from .adapters import DEFAULT_CHECKPOINT, predictor_for
    pred = predictor_for(str(checkpoint or DEFAULT_CHECKPOINT), fd.road_map)
    samples = samples_at(fd.tracks, list(case.track_ids), case.frame, pred.bank,
                         pred.cfg.features, case.case_id, index)
    modes, probs, _, context = pred.predict_with_context(samples)
    return Marginals(modes[:, :, :30], probs, context)


def game(m: Marginals, case: Case, drawn: tuple) -> np.ndarray:
    """``[6, N, 30, 2]``: the game's law over the product's drawn joint modes (its
    probabilities the prior), unsafe ones filtered, then covered
    (:func:`planner.joint.rescore.game_select`, all N drivers in one game)."""
    from planner.game.config import PlannerConfig
    from planner.joint.rescore import game_select
    cand, weight = drawn
    modes = joint_of(m, cand)
    return modes[game_select(modes, weight, case.present, case.scored, PlannerConfig())]


def game_rescored(m: Marginals, case: Case, learned: np.ndarray, drawn: tuple) -> np.ndarray:
    """``[6, N, 30, 2]``: the learned joint predictor's modes, each the game finds unsafe
    replaced by the safe joint mode of most weight under its law among the product's
    drawn ones (:func:`planner.joint.rescore.game_repair`)."""
    from planner.game.config import PlannerConfig
    from planner.joint.rescore import game_repair
    cand, weight = drawn
    return game_repair(learned, joint_of(m, cand), weight, case.present, PlannerConfig())


def game_pairs(m: Marginals, case: Case, learned: np.ndarray) -> np.ndarray:
    """``[6, N, 30, 2]``: the learned joint predictor's modes with each interacting
    pair's trajectories the game's pair modes over the marginals
    (:func:`planner.joint.case_pairs.game_pairs`)."""
    from planner.game.config import PlannerConfig
    from planner.joint.case_pairs import game_pairs as pairs
    return pairs(learned, m.modes, m.probs, case.present, PlannerConfig())


def game_readings(case: Case, m: Marginals, pairs: bool = False) -> dict:
    """``{"game": [N, 12]}``: the game's readings of every agent's marginal modes for a
    joint head that reads them, with ``pairs`` also ``"pairs": [N, N, 6, 6]``, its unsafe
    mode pairs (:func:`planner.joint.case_pairs.mode_readings`)."""
    from planner.game.config import PlannerConfig
    from planner.joint.case_pairs import mode_readings
    out = mode_readings(m.modes, m.probs, case.present, PlannerConfig(), pairs=pairs)
    return dict(zip(("game", "pairs"), out)) if pairs else {"game": out}


def learned_joint(checkpoint, case: Case, m: Marginals, anchor: np.ndarray,
                  default: str = "joint") -> tuple[np.ndarray, np.ndarray]:
    """The learned joint predictor's ``(modes [6, N, 30, 2], probs [6])`` of the case,
    anchored on the choices ``anchor [6, N]`` (the cover's); ``checkpoint``: a joint
    head's path or several (an ensemble of heads, their modes pooled by
    :func:`data.joint_select.pooled_cover`); None: the shipped ``default``, ``"joint"``
    or ``"game"`` (the one taught the game's readings)."""
    return pooled_cover(*heads_modes(checkpoint, case, m, anchor, default), case.scored)


def heads_modes(checkpoint, case: Case, m: Marginals, anchor: np.ndarray,
                default: str = "joint") -> tuple[np.ndarray, np.ndarray]:
    """Every head's ``(modes [H, 6, N, 30, 2], probs [H, 6])`` (:func:`learned_joint`'s
    arguments); each head loaded once a process."""
    from models.joint_net import load_joint, predict_joint
    paths = head_paths(checkpoint, default)
    for p in paths:
        if p not in _JOINT:
            _JOINT[p] = load_joint(p)[0]
    nets = [_JOINT[p] for p in paths]
    read = game_readings(case, m, any(net.cfg.pairs for net in nets)) \
        if any(net.cfg.game or net.cfg.pairs for net in nets) else {}
    out = [predict_joint(net, case, m.modes, m.probs, anchor, m.context, **read)
           for net in nets]
    return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])


def game_pooled(case: Case, heads: tuple) -> np.ndarray:
    """``[6, N, 30, 2]``: the game's law and safety over the heads' pooled modes
    (``heads = (modes [H, J, N, 30, 2], probs [H, J])``, each mode's prior its head's
    probability over ``H``), six that cover it (:func:`planner.joint.rescore.game_select`):
    the choice ``learned`` makes by the heads' law alone, made by the game's."""
    from planner.game.config import PlannerConfig
    from planner.joint.rescore import game_select
    pool, prior = pooled(*heads)
    return pool[game_select(pool, prior, case.present, case.scored, PlannerConfig())]


def head_paths(checkpoint, default: str = "joint") -> list[str]:
    """The joint heads' paths that ``checkpoint`` names (one path or several; None: the
    shipped ``default``, ``"joint"`` or ``"game"``)."""
    from .adapters import DEFAULT_GAME_JOINT, DEFAULT_JOINT
    paths = checkpoint or {"joint": DEFAULT_JOINT, "game": DEFAULT_GAME_JOINT}[default]
    return [str(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
