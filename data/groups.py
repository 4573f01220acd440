"""Mining groups of three: vehicles linked by interactions within one planning window.

A **group** is three vehicles of one file (and case) and the mined pairs
(:mod:`data.mining`, the *links*) among them, such that

* the links connect all three: a *chain* of two conflicts that share a vehicle, or a
  *triangle* of three (every member conflicts with at least one other member);
* the links' start frames lie within ``max_gap_s`` (default 2 s) of each other, so
  their interactions fall into one planning window;
* all three are observed from ``history_s`` before the group's frame to ``horizon_s``
  after it. The group's frame is the earliest of its links' start frames: every link's
  first arrival is then at least the miner's horizon ahead.

**Who counts.** Only vehicles whose paths conflict with another member's (a crossing or
a merge found by the pair miner, :data:`data.mining.ORDER_OPEN`). A queued follower
behind a conflicting vehicle, in its lane (a ``follow`` or ``diverge`` pair of
:mod:`data.lanes`), is not a member: the lane, not a style, orders the two, and it
stays traffic (:mod:`data.traffic`) that the planners check.

**Right-of-way order** (``agent_ids``, the tree's layer order): each link's leader
(its right of way: the map's rule, else arrival, see :mod:`data.mining`) before its
follower; members the links do not order (the two ends of a chain), or a triangle whose
links form a cycle, by their earliest arrival at one of their interaction points, then
by id. Groups come out sorted by (file, case, frame, ids).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

from .constants import FRAME_DT
from .mining import ORDER_OPEN, InteractionPair, MiningConfig
from .tracks import TrackTable

MAX_GAP_S = 2.0


@dataclass(frozen=True)
class Group:
    """Three vehicles in right-of-way order, the group's start frame and its links
    (``[leader id, follower id, kind, rule]`` each)."""

    file: int
    agent_ids: tuple[int, int, int]
    frame: int
    links: tuple
    shape: str  # "chain" or "triangle"
    case_id: int | None = None

    def to_json(self) -> dict:
        d = {"file": self.file, "agent_ids": list(self.agent_ids), "frame": self.frame,
             "shape": self.shape, "links": [list(x) for x in self.links]}
        if self.case_id is not None:
            d["case_id"] = self.case_id
        return d


def _order(ids, links: list[InteractionPair]) -> tuple[int, ...]:
    """Right-of-way order (see the module docstring)."""
    arrival = {i: float("inf") for i in ids}
    leads = set()
    for p in links:
        for vid, t in ((p.ego_id, p.ego_time_s), (p.opponent_id, p.opponent_time_s)):
            arrival[vid] = min(arrival[vid], p.frame + t / FRAME_DT)
        lead, follow = ((p.ego_id, p.opponent_id) if p.leader == "ego"
                        else (p.opponent_id, p.ego_id))
        leads.add((lead, follow))
    left, out = set(ids), []
    while left:
        free = [i for i in left if not any((j, i) in leads for j in left if j != i)]
        pick = min(free or left, key=lambda i: (arrival[i], i))
        out.append(pick)
        left.remove(pick)
    return tuple(out)


def mine_groups(pairs: list[InteractionPair], table: TrackTable,
                config: MiningConfig | None = None,
                max_gap_s: float = MAX_GAP_S) -> list[Group]:
    """The groups of three among one file's mined ``pairs`` (see the module docstring)."""
    cfg = config or MiningConfig()
    by_set: dict = {}
    for p in (p for p in pairs if p.kind in ORDER_OPEN):
        by_set.setdefault((p.case_id, frozenset((p.ego_id, p.opponent_id))), p)
    members: dict = {}
    for case, ids in by_set:
        for i in ids:
            members.setdefault((case, i), set()).update(ids - {i})
    found = set()
    for (case, hub), nbrs in members.items():
        for a, b in combinations(sorted(nbrs), 2):
            found.add((case, frozenset((hub, a, b))))
    groups = []
    for case, trio in found:
        links = [by_set[(case, frozenset(e))] for e in combinations(sorted(trio), 2)
                 if (case, frozenset(e)) in by_set]
        frames = [p.frame for p in links]
        if (max(frames) - min(frames)) * FRAME_DT > max_gap_s + 1e-9:
            continue
        frame = min(frames)
        tracks = [table.by_id(i, case) for i in trio]
        if not all(t.observed(frame - cfg.history_frames, frame + cfg.horizon_frames)
                   for t in tracks):
            continue
        ids = _order(sorted(trio), links)
        rows = tuple(sorted(
            ((p.ego_id, p.opponent_id) if p.leader == "ego" else (p.opponent_id, p.ego_id))
            + (p.kind, p.rule) for p in links))
        groups.append(Group(links[0].file, ids, frame, rows,
                            "triangle" if len(links) == 3 else "chain", case))
    groups.sort(key=lambda g: (g.file, g.case_id or 0, g.frame, g.agent_ids))
    return groups
