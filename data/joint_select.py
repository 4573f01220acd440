"""Choosing a case's joint modes from its agents' marginals (issue 47): numpy shared by
the planner's joint predictor, the learned joint head's anchors and the composition
root's ``evaluate-joint --protocol multi-agent``.

The marginals ``m`` are a :class:`Marginals` (``modes [N, K, T, 2]``, ``probs [N, K]``, one
row an agent); a *choice* ``[J, N]`` picks agent ``n``'s mode ``choice[j, n]`` in joint
mode ``j``:

* :func:`product_top`: the ``k`` most probable choices of the product of the marginals
  (each agent's mode chosen independently), best first;
* :func:`cover_choices`: ``k`` choices that cover the product's law, by
  :func:`greedy_cover`'s rule (minimise the expected distance from a joint mode of the
  law to the nearest chosen one, ``D`` the mean over the ``scored`` agents of the final
  displacement); the product has ``K^N`` joint modes, so the cover is chosen over
  ``draws`` choices drawn from it (and the product's ``k`` most probable), each drawn
  one weighing ``1 / draws``;
* :func:`pooled_cover`: ``k`` of the joint modes that several predictors (an ensemble of
  joint heads) give, by the same rule over their pooled law (each predictor's mode
  weights ``1 / H`` of its probability), so that every chosen mode is one predictor's
  whole scene mode and none an average of two that disagree on who goes first.
"""

from __future__ import annotations

import heapq
from typing import NamedTuple

import numpy as np

K_JOINT = 6
DRAWS = 512


class Marginals(NamedTuple):
    """Every agent's marginal: ``modes [N, K, T, 2]`` (m), ``probs [N, K]``; ``context [N,
    E]``, where the predictor gives it, what it encoded of each agent's scene (None:
    none)."""

    modes: np.ndarray
    probs: np.ndarray
    context: np.ndarray | None = None


def greedy_cover(weight: np.ndarray, dist: np.ndarray, k: int) -> list[int]:
    """The ``k`` (at most ``J``) indices chosen greedily to minimise ``sum_j w_j min_{s in
    S} D(j, s)`` (``weight [J]``, ``dist [J, J]``): :func:`cover`'s rule."""
    chosen, near = [], np.full(len(weight), np.inf)
    for _ in range(min(k, len(weight))):
        cost = (weight[:, None] * np.minimum(near[:, None], dist)).sum(0)
        cost[chosen] = np.inf
        best = int(np.argmin(cost))
        chosen.append(best)
        near = np.minimum(near, dist[:, best])
    return chosen


def product_top(m, k: int = K_JOINT) -> np.ndarray:
    """``[k, N]``: the ``k`` most probable mode choices of the product (best first; a
    best-first search over each agent's modes sorted by probability)."""
    order = np.argsort(-m.probs, axis=1, kind="stable")  # [N, K]
    logp = np.log(np.maximum(np.take_along_axis(m.probs, order, 1), 1e-300))
    n, kk = logp.shape
    start = (0,) * n
    heap, seen, out = [(-logp[:, 0].sum(), start)], {start}, []
    while heap and len(out) < k:
        neg, ranks = heapq.heappop(heap)
        out.append(ranks)
        for a in range(n):
            if ranks[a] + 1 < kk:
                nxt = ranks[:a] + (ranks[a] + 1,) + ranks[a + 1:]
                if nxt not in seen:
                    seen.add(nxt)
                    heapq.heappush(heap, (neg + logp[a, ranks[a]] - logp[a, ranks[a] + 1],
                                          nxt))
    return np.take_along_axis(order, np.asarray(out).T, 1).T


def product_draws(m: Marginals, rng: np.random.Generator, k: int = K_JOINT,
                  draws: int = DRAWS) -> tuple[np.ndarray, np.ndarray]:
    """``(choices [C, N], weight [C])``: the distinct choices among ``draws`` drawn from
    the product (and its ``k`` most probable), each weighing its share of the draws."""
    n, kk = m.probs.shape
    drawn = np.stack([rng.choice(kk, size=draws, p=m.probs[a] / m.probs[a].sum())
                      for a in range(n)], 1)  # [draws, N]
    cand = np.unique(np.concatenate([product_top(m, k), drawn]), axis=0)  # [C, N]
    weight = np.array([(drawn == c).all(1).sum() for c in cand], float)
    return cand, weight / weight.sum()


def final_distance(m: Marginals, cand: np.ndarray, scored: np.ndarray) -> np.ndarray:
    """``[C, C]``: the mean over the ``scored`` agents of the final displacement between
    the joint modes of two choices."""
    final = m.modes[:, :, -1]  # [N, K, 2]
    per_agent = np.linalg.norm(final[:, :, None] - final[:, None], axis=-1)  # [N, K, K]
    return np.mean([per_agent[a][cand[:, a][:, None], cand[:, a][None]]
                    for a in np.flatnonzero(scored)], 0)


def modes_distance(modes: np.ndarray, scored: np.ndarray | None = None) -> np.ndarray:
    """``[C, C]``: the mean over the ``scored`` agents (None: all) of the final
    displacement between joint modes ``modes [C, N, T, 2]``."""
    final = modes[:, :, -1] if scored is None else modes[:, scored, -1]  # [C, n, 2]
    return np.linalg.norm(final[:, None] - final[None], axis=-1).mean(-1)


def cover_of(m: Marginals, drawn: tuple, scored: np.ndarray, k: int = K_JOINT) -> np.ndarray:
    """``[k, N]``: the choices of ``drawn = (choices, weights)`` (:func:`product_draws`)
    that cover their law."""
    cand, weight = drawn
    return cand[greedy_cover(weight, final_distance(m, cand, scored), k)]


def cover_choices(m: Marginals, scored: np.ndarray, rng: np.random.Generator,
                  k: int = K_JOINT, draws: int = DRAWS) -> np.ndarray:
    """``[k, N]``: the mode choices that cover the product's law (module docstring)."""
    return cover_of(m, product_draws(m, rng, k, draws), scored, k)


def joint_of(m: Marginals, choice: np.ndarray) -> np.ndarray:
    """``[J, N, T, 2]``: the joint modes that take agent ``n``'s mode ``choice[j, n]``."""
    return m.modes[np.arange(m.modes.shape[0])[None], choice]


def pooled_cover(modes: np.ndarray, probs: np.ndarray, scored: np.ndarray,
                 k: int = K_JOINT) -> tuple[np.ndarray, np.ndarray]:
    """``(modes [k, N, T, 2], probs [k])``: the ``k`` of ``H`` predictors' joint modes
    (``modes [H, J, N, T, 2]``, ``probs [H, J]``) that cover their pooled law, ``D`` the
    mean over the ``scored`` agents of the final displacement; the chosen modes' probs
    renormalised. One predictor (``H = 1``) keeps its modes as they are."""
    if len(probs) == 1:
        return modes[0], probs[0]
    pool, weight = pooled(modes, probs)
    chosen = greedy_cover(weight, modes_distance(pool, scored), k)
    return pool[chosen], weight[chosen] / weight[chosen].sum()


def pooled(modes: np.ndarray, probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(modes [H J, N, T, 2], weight [H J])``: ``H`` predictors' joint modes (``modes
    [H, J, N, T, 2]``, ``probs [H, J]``) as one law, each mode weighing its predictor's
    probability over ``H``."""
    return modes.reshape(-1, *modes.shape[2:]), probs.reshape(-1) / len(probs)
