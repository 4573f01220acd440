"""Anchors (``InferenceConfig.searches="anchors"``): a budgeted middle way between one
search at the estimate and one search per candidate, measured and not the default.

Only the three candidates nearest ``m - sd``, ``m`` and ``m + sd`` of the
posterior are searched (:func:`anchor_candidates`; a sharp posterior: its mode and
its two neighbours), ``anchor_searches`` of them per step in turn, each read while at
most ``ceil(3 / anchor_searches) - 1`` steps old; every other candidate gets the
pooled law of the anchors (the per-candidate law of :mod:`planner.inference`), and ``lambda`` is the
anchors' posterior-weighted mean. Each search keeps the opponent's own budget (smaller
ones are biased, *Opponent model* in the README). Measured on the 12 contested pairs
of the FT training files (courteous-opponent / both-egoistic, staying within 0.1
from 1.5 s): one anchor search per step 2/12 and 1/12 at an 82 ms ego step, two
3/12 and 0/12 at 124 ms, against 3/12 and 0/12 for one search at the estimate and 5/12
and 4/12 for one search per candidate (291 ms): three points of the gamma axis do not
carry what eleven do.
"""

from __future__ import annotations

import numpy as np

N_ANCHORS = 3  # the candidates nearest m - sd, m and m + sd of the posterior


def anchor_candidates(weights: np.ndarray, gammas: np.ndarray) -> np.ndarray:
    """``[3]`` sorted candidate indices: those nearest ``m - sd``, ``m`` and ``m + sd`` of
    the posterior ``weights [M]`` over ``gammas [M]`` (``m`` its mean, ``sd`` its standard
    deviation), made distinct by adding the neighbours of the outermost, above first and
    then below (so a sharp posterior reads its mode and the two candidates beside it)."""
    w, g = np.asarray(weights, dtype=float), np.asarray(gammas, dtype=float)
    m = float(w @ g)
    sd = float(np.sqrt(w @ (g - m) ** 2))
    idx = sorted({int(np.argmin(np.abs(g - p))) for p in (m - sd, m, m + sd)})
    n = min(N_ANCHORS, len(g))
    while len(idx) < n:
        lo, hi = idx[0], idx[-1]
        if hi + 1 < len(g) and (len(idx) % 2 == 1 or lo == 0):
            idx.append(hi + 1)
        else:
            idx.insert(0, lo - 1)
    return np.array(idx)


class SearchCache:
    """The latest search of each candidate (``searches="anchors"``): its step, action
    values ``[A]``, standard errors ``[A]`` and evidence weight lambda."""

    def __init__(self) -> None:
        self.step = 0
        self.searches = 0  # every search's serial number, so that the anchors take turns
        self.latest: dict[int, tuple[int, int, np.ndarray, np.ndarray, float]] = {}

    def due(self, anchors: np.ndarray, n: int) -> list[int]:
        """The ``n`` anchors whose latest search is oldest (never searched first)."""
        order = {int(i): self.latest[int(i)][1] if int(i) in self.latest else -1
                 for i in anchors}
        return sorted(order, key=lambda i: (order[i], i))[:n]

    def store(self, i: int, values: np.ndarray, se: np.ndarray, lam: float) -> None:
        self.latest[int(i)] = (self.step, self.searches, np.asarray(values),
                               np.asarray(se), float(lam))
        self.searches += 1

    def read(self, anchors: np.ndarray, weights: np.ndarray, shape: tuple[int, int],
             max_age: int) -> tuple[np.ndarray, np.ndarray, float]:
        """``(R [M, A], se [M, A], lambda)``: the anchors' values at most ``max_age``
        steps old (NaN elsewhere: the law pools them from those), lambda their
        posterior-weighted mean."""
        values, se = np.full(shape, np.nan), np.full(shape, np.nan)
        lam, w = [], []
        for i in anchors:
            got = self.latest.get(int(i))
            if got is not None and self.step - got[0] <= max_age:
                values[i], se[i] = got[2], got[3]
                lam.append(got[4])
                w.append(weights[i])
        total = float(np.sum(w))
        return values, se, float(np.dot(w, lam) / total) if total > 0 else 0.0

    def advance(self) -> None:
        """The next step begins (the stored searches age by one)."""
        self.step += 1
