"""Predictor evaluation: the protocol of ``phmcts evaluate``.

Protocol: every vehicle with 40 consecutive frames (1 s history, 3 s future), windows
starting every 10 frames from each track's first frame, over the chosen files. The model
and constant velocity (the current velocity held for 3 s) are scored on the same windows.
See :mod:`data.metrics` for the metric definitions.
"""

from __future__ import annotations

import numpy as np

from data import metrics as M
from data.constants import FRAME_DT

EVAL_STRIDE = 10


def score(modes: np.ndarray, probs: np.ndarray, covs: np.ndarray, samples: dict) -> dict:
    """Model metrics for ``modes [B, K, F, 2]`` etc. against ``samples['fut']``."""
    gt = samples["fut"].astype(np.float64)
    min_ade, min_fde, best = M.min_ade_fde(modes, gt)
    top = np.argmax(probs, axis=1)
    rows = np.arange(len(gt))
    d1 = M.displacements(modes[rows, top][:, None], gt)[:, 0]
    miss = M.misses(modes[:, :, -1], gt[:, -1], samples["fut_heading"].astype(np.float64),
                    samples["fut_speed"].astype(np.float64))
    k = modes.shape[1]
    return {f"minADE{k}": float(min_ade.mean()), f"minFDE{k}": float(min_fde.mean()),
            f"MR{k}": float(miss.mean()), "ADE1": float(d1.mean()),
            "FDE1": float(d1[:, -1].mean()),
            "NLL": float(M.mixture_nll(modes, probs, covs, gt).mean()),
            "coverage": M.coverage(modes, covs, gt, best)}


DISAGREEMENT_EDGES = (0.1, 0.2, 0.4, 0.8)  # tr(spread) / tr(members' own), per window


def coverage_by_disagreement(modes: np.ndarray, covs: np.ndarray, aleatoric: np.ndarray,
                             epistemic: np.ndarray, samples: dict, level: float = 0.9,
                             edges=DISAGREEMENT_EDGES) -> dict[str, list[float]]:
    """The ``level`` coverage of the minADE mode's ellipses (all steps) in bins of the
    members' disagreement: per window, the mean over the horizon of ``tr(E) / tr(A)``
    (the spread's share against the members' own variance, :func:`models.ensemble.
    combine_parts`) of that mode; bins cut at the fixed ``edges``. ``modes [B, K, F, 2]``,
    ``covs``, ``aleatoric``, ``epistemic [B, K, F, 2, 2]``. Returns ``{"edges", "share"
    (of the windows per bin), "coverage" (None: an empty bin)}``. Whether the spread can
    flag the windows a calibration under-covers: if coverage is flat across the bins on
    the calibration's own roundabout, no rule of the spread fitted there can widen a new
    roundabout's ellipses more than the spread itself already does."""
    gt = samples["fut"].astype(np.float64)
    _, _, best = M.min_ade_fde(modes, gt)
    rows = np.arange(len(gt))
    tr_a = np.trace(aleatoric[rows, best], axis1=-2, axis2=-1)
    tr_e = np.trace(epistemic[rows, best], axis1=-2, axis2=-1)
    ratio = np.mean(tr_e / np.maximum(tr_a, 1e-12), axis=1)  # [B]
    inside = M.inside_ellipses(modes, covs, gt, best)(level)  # [B, F]
    b = np.searchsorted(np.asarray(edges, float), ratio, side="right")
    share, cov = [], []
    for c in range(len(edges) + 1):
        sel = b == c
        share.append(float(sel.mean()))
        cov.append(float(inside[sel].mean()) if sel.any() else None)
    return {"edges": [float(e) for e in edges], "share": share, "coverage": cov}


def plot_coverage(by_step: dict[str, list[float]], dt: float = FRAME_DT, ax=None,
                  title: str = ""):
    """Reliability of the covariances by horizon: each level's coverage per step against
    its nominal value (dotted). Returns the axes; never shows."""
    from data.plotting import new_axes
    ax = new_axes(ax, (6, 4))
    for lv, cov in by_step.items():
        t = dt * np.arange(1, len(cov) + 1)
        line, = ax.plot(t, cov, label=f"{float(lv):.0%} ellipse")
        ax.axhline(float(lv), color=line.get_color(), linestyle=":", linewidth=1)
    ax.set_xlabel("horizon [s]")
    ax.set_ylabel("share of true positions inside")
    ax.set_ylim(0, 1.02)
    ax.set_title(title or "coverage of the minADE mode's ellipses (dotted: nominal)",
                 fontsize=10)
    ax.legend(loc="lower left")
    return ax


def constant_velocity(samples: dict, dt: float = FRAME_DT) -> dict:
    gt = samples["fut"].astype(np.float64)
    cur = samples["hist"][:, -1].astype(np.float64)
    cv = M.constant_velocity(cur[:, :2], cur[:, 2:4], gt.shape[1], dt)
    d = M.displacements(cv[:, None], gt)[:, 0]
    miss = M.misses(cv[:, None, -1], gt[:, -1], samples["fut_heading"].astype(np.float64),
                    samples["fut_speed"].astype(np.float64))
    return {"ADE": float(d.mean()), "FDE": float(d[:, -1].mean()), "MR": float(miss.mean())}


def member_nll(raw: tuple, samples: dict) -> list[float]:
    """Each member's NLL alone, from :meth:`EnsemblePredictor.members_raw` output."""
    gt = samples["fut"].astype(np.float64)
    modes, probs, covs = raw
    return [float(M.mixture_nll(modes[m], probs[m], covs[m], gt).mean())
            for m in range(len(modes))]


def round_floats(d, digits: int = 4):
    if isinstance(d, dict):
        return {k: round_floats(v, digits) for k, v in d.items()}
    if isinstance(d, list):
        return [round_floats(v, digits) for v in d]
    return round(d, digits) if isinstance(d, float) else d
