"""Wiring mined groups of three and the M-agent planner (the composition root for
``scenes --agents 3``, ``plan --agents 3`` and ``experiment groups``).

The ego is the group's first agent (it has the right of way over the others it meets);
the heuristic predicts every other member, at the group's frame, as for a pair
(:mod:`phmcts.wiring.planning`): ``learned`` — the ensemble on its recorded history;
``noisy-gt`` — its recorded future with N(0, 0.4^2) m noise, K = 6; ``none``.
``agents = 2`` plans the group's first two members alone (the pair inside the group).
"""

from __future__ import annotations

import numpy as np

from data.errors import DataError
from data.groups import mine_groups
from data.prediction import Prediction
from data.scene import GroupScene, build_group_scene
from planner.game.config import PlannerConfig
from planner.game.game import Agent
from planner.game.ranges import ranges_from_prediction

from . import adapters
from .planning import K_NOISY, NOISE_M, owed_stop
from .sources import ORDER_OPEN_MINING, FileData, mined, nth


def groups_of(fd: FileData, pairs=None) -> list:
    """The file's mined groups of three (:func:`data.groups.mine_groups`; ``pairs``: the
    file's mined pairs, if already mined)."""
    return mine_groups(mined(fd, ORDER_OPEN_MINING) if pairs is None else pairs, fd.tracks)


def group_scene_of(fd: FileData, index: int) -> GroupScene:
    pairs = mined(fd, ORDER_OPEN_MINING)
    group = nth(groups_of(fd, pairs), index, fd, ("groups of three", "groups", "--group"))
    return build_group_scene(fd.tracks, group, pairs, fd.road_map)


def group_agents(gs: GroupScene, gammas, m: int) -> list[Agent]:
    """The first ``m`` members as planner agents with courtesies ``gammas [m]``."""
    if not 2 <= m <= len(gs.agents):
        raise DataError(f"--agents must be 2 to {len(gs.agents)} for a group, got {m}")
    if len(gammas) != m:
        raise DataError(f"{m} agents need {m} gammas, got {len(gammas)}")
    return [Agent(a.path, float(np.clip(a.s0, 0, a.path.length)), a.v0, a.length, a.width,
                  float(g), gs.speed_limit_mps, owed_stop(a))
            for a, g in zip(gs.agents[:m], gammas)]


def member_prediction(heuristic: str, fd: FileData, gs: GroupScene, i: int,
                      rng: np.random.Generator, checkpoint=None) -> Prediction | None:
    """The heuristic's prediction of member ``i`` at the group's frame."""
    a, frame = gs.agents[i], gs.group.frame
    if heuristic == "none":
        return None
    if heuristic == "noisy-gt":
        fut = a.future[:30]
        if len(fut) < 25:
            raise DataError(f"member {a.track.track_id}'s recorded future is shorter than "
                            "the 2.5 s horizon")
        return Prediction.from_ground_truth(fut, gs.dt, frame * gs.dt, a.track.track_id, rng,
                                            K_NOISY, NOISE_M)
    if heuristic == "learned":
        from models.features import sample_at
        pred = adapters.predictor_for(str(checkpoint or adapters.DEFAULT_CHECKPOINT),
                                      fd.road_map)
        sample = sample_at(fd.tracks, a.track.track_id, frame, pred.bank, pred.cfg.features,
                           gs.group.case_id)
        return pred.predict(sample, [a.track.track_id], [frame * gs.dt])[0]
    raise DataError(f"unknown heuristic {heuristic!r}")


def group_ranges(heuristic: str, fd: FileData, gs: GroupScene, agents: list[Agent],
                 cfg: PlannerConfig, rng: np.random.Generator, checkpoint=None) -> list:
    """``[None] + [ranges about member i]``: the ego's heuristic on every other member."""
    out = [None]
    for i in range(1, len(agents)):
        pred = member_prediction(heuristic, fd, gs, i, rng, checkpoint)
        out.append(None if pred is None else ranges_from_prediction(pred, agents[i], cfg, i))
    return out


def group_traffic(kind: str, fd: FileData, gs: GroupScene, m: int, checkpoint=None) -> list:
    """The obstacles a group plan of its first ``m`` members checks: the traffic as
    ``kind`` says, plus, with ``m`` below the group's size, the members left out (as
    traffic of the same kind: they are still on the road)."""
    from .planning import obstacles_at
    return obstacles_at(kind, fd, gs.traffic + tuple(a.track for a in gs.agents[m:]),
                        gs.group.frame, gs.group.case_id, checkpoint)
