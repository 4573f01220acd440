"""Two vehicles in one lane: the conflicts of a shared approach (diverging, following).

The pair miner's crossing and merging conflicts (:mod:`data.mining`) need a separate
approach on both paths. Two vehicles that come down one lane, one behind the other,
conflict too: the one behind cannot pass the one ahead while they share the lane. Their
paths **share a lane** when

* they are within ``conflict_distance_m`` of each other from within ``min_approach_m``
  of the start of at least one path (so it is no crossing or merge seen late), gaps in
  that closeness shorter than ``ip_search_m`` bridged (two vehicles' lines in one lane
  wander apart by tens of centimetres);
* the shared stretch is at least ``merge_length_m`` long on both paths, and both travel
  it the same way (headings within 90 degrees at its middle).

The stretch's end is the **interaction point**: where the paths separate (``diverge``,
one turns off), or where one of them ends while still on the other (``follow``: no
split within the recording; the point then ``ip_search_m`` back from that end, so that
both vehicles reach it within their records). Timing, start frame and the rest are the
miner's, as for every conflict: a queue whose cars pass one point more than
``max_arrival_gap_s`` apart is no pair. The leader is the one ahead in the lane at the start frame
(``rule = "lane"``): known then, and whatever the map says about the lane's yield or
stop line, it says for both. The experiments that ask who goes first take only the
conflicts that leave it open (:data:`data.mining.ORDER_OPEN`): in one lane nobody's
style changes the order.
"""

from __future__ import annotations

import numpy as np

SHARED_KINDS = ("diverge", "follow")


def _first_run(close: np.ndarray, s: np.ndarray, bridge_m: float) -> tuple[int, int] | None:
    """``(first, last)`` indices of the first run of ``close [n]`` (arc lengths ``s
    [n]``), gaps shorter than ``bridge_m`` bridged; None if nothing is close."""
    idx = np.flatnonzero(close)
    if len(idx) == 0:
        return None
    breaks = np.flatnonzero(np.diff(s[idx]) >= bridge_m)
    last = idx[breaks[0]] if len(breaks) else idx[-1]
    return int(idx[0]), int(last)


def _starts_on(x, y, cfg) -> bool:
    """Whether path ``x`` comes within the conflict distance of path ``y`` in its first
    ``min_approach_m`` (the cheap test that rules most pairs out)."""
    head = x.path.points[:int(np.searchsorted(x.path.s, cfg.min_approach_m))]
    return len(head) > 0 and bool(np.any(y.tree.query(head)[0] < cfg.conflict_distance_m))


def shared_lane(a, b, cfg):
    """``(ip [2], s_a, s_b, kind)`` of the lane two paths share from before either's
    first separate approach (``a``, ``b``: the miner's agents, with ``path`` and
    ``tree``; ``cfg``: its :class:`data.mining.MiningConfig`), or None."""
    if not any(_starts_on(x, y, cfg) for x, y in ((a, b), (b, a))):
        return None  # a separate approach on both: a crossing or merge, not one lane
    runs = []
    for x, y in ((a, b), (b, a)):
        d, _ = y.tree.query(x.path.points)
        run = _first_run(d < cfg.conflict_distance_m, x.path.s, cfg.ip_search_m)
        if run is None:
            return None
        runs.append(run)
    (a0, a1), (b0, b1) = runs  # one of a0, b0 lies in its path's first min_approach_m
    if min(a.path.s[a1] - a.path.s[a0], b.path.s[b1] - b.path.s[b0]) < cfg.merge_length_m:
        return None
    mid_a = 0.5 * (a.path.s[a0] + a.path.s[a1])
    mid_b, _ = b.path.project(a.path.xy(mid_a))
    if np.cos(float(a.path.heading(mid_a)) - float(b.path.heading(float(mid_b)))) <= 0:
        return None  # the same road, opposite ways
    ends = a1 == len(a.path.s) - 1 or b1 == len(b.path.s) - 1
    if ends:  # back from the end of a record, so that both reach the point in theirs
        a1 = max(int(np.searchsorted(a.path.s, a.path.s[a1] - cfg.ip_search_m)), a0)
    pa = a.path.points[a1]
    sb, _ = b.path.project(pa)
    ip = 0.5 * (pa + b.path.xy(sb))
    s_a = float(a.path.project(ip, s_hint=a.path.s[a1], window_m=2.0)[0])
    s_b = float(b.path.project(ip, s_hint=float(sb), window_m=2.0)[0])
    return ip, s_a, s_b, "follow" if ends else "diverge"
