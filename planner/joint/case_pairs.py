"""The pair game inside a case of ``N`` drivers (issue 47, method ``game_pairs``): the
game over the marginal modes, as for a mined pair (:mod:`planner.joint.modes`), for the
case's interacting pairs, the other drivers from a joint predictor.

* **interacting pairs**: two drivers interact when the game's safety rules out at least
  one of their ``K x K`` mode pairs (grown boxes that overlap at some step): only then has
  the game something to decide. The pairs are taken disjoint, most conflicted first (the
  product's mass on the unsafe mode pairs), so a driver is in one pair at most.
* **leader**: of a pair, the driver whose most probable mode reaches the pair's point of
  closest approach (of those two modes) first moves first in the Stackelberg game; ties
  to the lower index. Read from the marginals, never from the future.
* **the pair's modes**: the game's law over its ``K x K`` mode pairs
  (:func:`planner.joint.modes.game_law`, courtesies 0.5, the fitted rationality), its
  unsafe mode pairs filtered out (unless none is safe), then the ``J`` that cover it
  (:func:`data.joint_select.greedy_cover`), as a mined pair's.
* **combined into the case's ``J`` modes**: the joint predictor's scene modes give every
  driver; each interacting pair's trajectories in them are replaced by the game's pair
  modes, matched one to one to the scene modes by the least total mean final
  displacement from what the joint predictor had for the pair there
  (:func:`scipy.optimize.linear_sum_assignment`), a pair mode that would meet a driver
  outside the pair unsafely in a scene mode (the others as the joint predictor has them
  there: the game's safety) put there only where no safe match is left. So every one of
  the game's pair modes appears once, and the drivers outside the pairs keep the joint
  predictor's modes.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from data.joint_metrics import boxes_overlap, mode_headings, modes_overlap
from data.joint_select import greedy_cover, modes_distance

from ..game.config import PlannerConfig
from .modes import RATIONALITY, ModeScores, game_law, grown
from .rescore import grid_egoism


def _pair_unsafe(modes, h, sizes, a: int, b: int) -> np.ndarray:
    """``[K, K]``: mode ``i`` of ``a`` with mode ``j`` of ``b`` overlap (``modes [N, K, T,
    2]``, ``h [N, K, T]`` headings, ``sizes`` grown)."""
    return boxes_overlap(modes[a][:, None], h[a][:, None], sizes[a],
                         modes[b][None], h[b][None], sizes[b]).any(-1)


def unsafe_pairs(modes: np.ndarray, present: tuple, cfg: PlannerConfig) -> dict:
    """``{(a, b): unsafe [K, K]}`` (``b < a``) for every two drivers with at least one
    unsafe mode pair (grown boxes overlapping at some step) among the marginals ``modes
    [N, K, T, 2]``; ``present`` as in :func:`planner.joint.rescore.game_weights`."""
    start, heading0, _, sizes = present
    h = mode_headings(modes.transpose(1, 0, 2, 3), start, heading0).transpose(1, 0, 2)
    box = grown(sizes, cfg)
    reach = max(length + width for length, width in box)  # (>= two half-diagonals)
    out = {}
    for a in range(len(modes)):
        for b in range(a):
            if np.linalg.norm(modes[a][:, None] - modes[b][None], axis=-1).min() > reach:
                continue
            bad = _pair_unsafe(modes, h, box, a, b)
            if bad.any():
                out[(a, b)] = bad
    return out


def interacting_pairs(modes: np.ndarray, probs: np.ndarray, present: tuple,
                      cfg: PlannerConfig) -> list[tuple[int, int, np.ndarray]]:
    """Disjoint ``(a, b, unsafe [K_a, K_b])`` (``a < b``), most conflicted first (module
    docstring), of the marginals ``modes [N, K, T, 2]``, ``probs [N, K]``."""
    found = sorted(((float((probs[a][:, None] * probs[b][None] * bad).sum()), b, a, bad.T)
                    for (a, b), bad in unsafe_pairs(modes, present, cfg).items()),
                   key=lambda f: (-f[0], f[1], f[2]))
    used, out = set(), []
    for _, a, b, bad in found:
        if a not in used and b not in used:
            used |= {a, b}
            out.append((a, b, bad))
    return out


def mode_readings(modes: np.ndarray, probs: np.ndarray, present: tuple,
                  cfg: PlannerConfig, *, pairs: bool = False):
    """``[N, 2 K]``: what the game reads of every driver's marginal modes, for a joint
    predictor to learn from: each mode's expected number of unsafe encounters, ``sum_{j
    != i} sum_l p_jl unsafe(i k, j l)`` (the game's safety under the product), then its
    egoism (:func:`planner.joint.rescore.grid_egoism`, the game's reward). With
    ``pairs``, ``(that, unsafe [N, N, K, K] bool)``: the game's safety of every two
    drivers' mode pairs, ``unsafe[a, b, k, l]`` = mode ``k`` of ``a`` meets mode ``l`` of
    ``b`` (grown boxes overlapping at some step; symmetric, ``False`` on the diagonal):
    who must yield to whom in which modes, which one driver's readings cannot carry."""
    n, k = probs.shape
    conflict = np.zeros((n, k))
    unsafe = np.zeros((n, n, k, k), bool)
    for (a, b), bad in unsafe_pairs(modes, present, cfg).items():
        conflict[a] += bad @ probs[b]
        conflict[b] += bad.T @ probs[a]
        unsafe[a, b], unsafe[b, a] = bad, bad.T
    start, _, v0, _ = present
    eg = np.stack([grid_egoism(modes[i], start[i], v0[i], cfg) for i in range(n)])
    single = np.concatenate([conflict, eg], 1)
    return (single, unsafe) if pairs else single


def leader_first(modes: np.ndarray, probs: np.ndarray, a: int, b: int) -> bool:
    """Whether ``a`` leads ``b``: its most probable mode reaches their closest approach
    first (module docstring)."""
    pa, pb = modes[a, np.argmax(probs[a])], modes[b, np.argmax(probs[b])]
    d = np.linalg.norm(pa[:, None] - pb[None], axis=-1)  # [T, T]
    ta, tb = np.unravel_index(np.argmin(d), d.shape)
    return bool(ta <= tb)


def pair_modes(modes: np.ndarray, probs: np.ndarray, present: tuple, lead: int,
               follow: int, unsafe: np.ndarray, cfg: PlannerConfig, *, k: int = 6,
               rationality: float = RATIONALITY) -> np.ndarray:
    """``[k', 2, T, 2]`` (leader, follower; ``k' <= k``): the mode pairs that cover the
    game's law over the pair's safe ones of its ``K x K`` (all, if none is safe;
    ``unsafe [K_lead, K_follow]``)."""
    start, _, v0, _ = present
    eg = [grid_egoism(modes[i], start[i], v0[i], cfg) for i in (lead, follow)]
    scores = ModeScores(None, probs[lead], probs[follow], ~unsafe, eg[0], eg[1])
    law = game_law(scores, rationality=rationality)  # [K_L K_F], the leader slowest
    safe = ~unsafe.reshape(-1)
    keep = np.flatnonzero(safe) if safe.any() else np.arange(len(law))
    li, fi = np.divmod(keep, len(probs[follow]))
    joint = np.stack([modes[lead][li], modes[follow][fi]], 1)  # [C, 2, T, 2]
    return joint[greedy_cover(law[keep] / law[keep].sum(), modes_distance(joint), k)]


def game_pairs(scene: np.ndarray, modes: np.ndarray, probs: np.ndarray, present: tuple,
               cfg: PlannerConfig) -> np.ndarray:
    """``[J, N, T, 2]``: a joint predictor's ``scene`` modes ``[J, N, T, 2]`` with each
    interacting pair's trajectories replaced by the game's pair modes over the marginals
    ``modes [N, K, T, 2]``, ``probs [N, K]`` (module docstring)."""
    out = scene.copy()
    for a, b, bad in interacting_pairs(modes, probs, present, cfg):
        lead, follow = (a, b) if leader_first(modes, probs, a, b) else (b, a)
        if lead != a:
            bad = bad.T
        game = pair_modes(modes, probs, present, lead, follow, bad, cfg, k=len(scene))
        have = scene[:, [lead, follow], -1]  # [J, 2, 2]
        cost = np.linalg.norm(have[:, None] - game[None, :, :, -1], axis=-1).mean(-1)
        cost += UNSAFE_COST * _clashes(out, game, (lead, follow), present, cfg)
        rows, cols = linear_sum_assignment(cost)  # (fewer pair modes: some j keep theirs)
        out[np.ix_(rows, [lead, follow])] = game[cols]
    return out


UNSAFE_COST = 1e3  # m: a pair mode that meets the others unsafely goes where none is safe


def _clashes(scene: np.ndarray, game: np.ndarray, pair: tuple, present: tuple,
             cfg: PlannerConfig) -> np.ndarray:
    """``[J, G]`` bool: the game's pair mode ``g`` put into scene mode ``j`` has a driver
    of the pair meet one outside it unsafely (grown boxes; the others as the joint
    predictor has them in ``j``)."""
    start, heading0, _, sizes = present
    j, n = len(scene), scene.shape[1]
    put = np.repeat(scene[:, None], len(game), 1)  # [J, G, N, T, 2]
    put[:, :, list(pair)] = game[None]
    across = [(a, b) for a in pair for b in sorted(set(range(n)) - set(pair))]
    hit = modes_overlap(put.reshape(-1, n, *scene.shape[2:]), start, heading0,
                        grown(sizes, cfg), across)
    return hit.reshape(j, len(game))
