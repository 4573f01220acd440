"""Joint prediction of several agents and its metrics (numpy; the INTERPRET challenge's
multi-agent track and the Waymo interaction task).

A :class:`JointPrediction` holds ``J`` joint modes of ``A`` agents together: ``modes [J,
A, T, 2]`` (m), ``probs [J]`` (sum 1), ``covs [J, A, T, 2, 2]`` (m^2). Step ``i`` is the
position at ``t0 + (i + 1) dt``, as in :class:`data.prediction.Prediction`.

Metrics of one window against the truth ``gt [A, T, 2]``, over the ``k`` most probable
joint modes (ties: the lower index):

* ``minJointADE_k`` / ``minJointFDE_k``: the minimum over the modes of the mean over the
  agents of the average / final displacement: one joint mode serves every agent (the
  marginal minADE lets each agent pick its own).
* ``jointMR_k``: the window misses when no joint mode has *every* agent within the
  INTERPRET thresholds at the final step (those of :func:`data.metrics.misses`: 1 m
  laterally, 1-2 m longitudinally by the final speed, in the truth's final heading
  frame).
* ``overlap_rate``: the most probable joint mode puts two agents' boxes (length x width,
  heading along the mode's motion) over one another at some step (Waymo's overlap rate,
  averaged over windows).
* ``nll``: ``-log sum_j p_j prod_{a, t} N(gt_{a,t}; mu_{j,a,t}, Sigma_{j,a,t})`` over the
  same ``k`` modes (their probabilities renormalised: the prediction as submitted),
  divided by ``A T`` (nats per agent-step; within a mode the agents and the steps are
  independent Gaussians, as the marginal NLL of :mod:`data.metrics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import metrics as M
from .prediction import PROB_TOLERANCE, Prediction, mixture_arrays, store_mixture

JOINT_K = 6


@dataclass(frozen=True)
class JointPrediction:
    """``J`` joint modes of ``A`` agents (see the module docstring)."""

    modes: np.ndarray
    probs: np.ndarray
    covs: np.ndarray
    dt: float
    t0: float

    def __post_init__(self) -> None:
        modes, probs, covs = mixture_arrays(self)
        if modes.ndim != 4 or modes.shape[-1] != 2 or min(modes.shape[:3]) < 1:
            raise ValueError(f"joint modes must be [J, A, T, 2], got {modes.shape}")
        if probs.shape != modes.shape[:1] or covs.shape != (*modes.shape, 2):
            raise ValueError("joint probs must be [J] and covs [J, A, T, 2, 2]")
        if not (np.all(np.isfinite(modes)) and np.all(np.isfinite(covs))
                and np.all(probs >= 0) and abs(probs.sum() - 1) <= PROB_TOLERANCE):
            raise ValueError("a joint prediction needs finite modes and covariances and "
                             "probabilities >= 0 that sum to 1")
        store_mixture(self, modes, probs, covs)

    @property
    def j(self) -> int:
        return self.modes.shape[0]

    def top(self, k: int = JOINT_K) -> "JointPrediction":
        """The ``k`` most probable joint modes, renormalised (ties: the lower index)."""
        idx = np.argsort(-self.probs, kind="stable")[:k]
        return JointPrediction(self.modes[idx], self.probs[idx] / self.probs[idx].sum(),
                               self.covs[idx], self.dt, self.t0)

    @classmethod
    def from_marginals(cls, preds: list[Prediction]) -> "JointPrediction":
        """The product of marginals: every combination of the agents' modes (``K_1 x K_2
        x ...`` joint modes, agent 0's index slowest), ``p = prod_a p_a``. The
        predictions must share their time grid."""
        first = preds[0]
        if any(p.steps != first.steps or abs(p.dt - first.dt) > 1e-9
               or abs(p.t0 - first.t0) > 1e-6 for p in preds):
            raise ValueError("joint modes need marginals on one time grid")
        grid = np.stack(np.meshgrid(*[np.arange(p.k) for p in preds], indexing="ij"),
                        -1).reshape(-1, len(preds))
        modes = np.stack([p.modes[grid[:, a]] for a, p in enumerate(preds)], 1)
        covs = np.stack([p.covs[grid[:, a]] for a, p in enumerate(preds)], 1)
        probs = np.prod([p.probs[grid[:, a]] for a, p in enumerate(preds)], axis=0)
        return cls(modes, probs, covs, first.dt, first.t0)


def headings(start: np.ndarray, path: np.ndarray, heading0: np.ndarray) -> np.ndarray:
    """``[..., T]`` headings along positions ``path [..., T, 2]`` from ``start [..., 2]``:
    each step's direction of motion, the last heading held where a step moves under 1
    cm (``heading0 [...]`` before any motion)."""
    pts = np.concatenate([start[..., None, :], path], -2)
    d = np.diff(pts, axis=-2)
    moving = np.hypot(d[..., 0], d[..., 1]) > 0.01
    h = np.arctan2(d[..., 1], d[..., 0])
    out = np.empty(h.shape)
    last = np.asarray(heading0, dtype=float).copy()
    for t in range(h.shape[-1]):
        last = np.where(moving[..., t], h[..., t], last)
        out[..., t] = last
    return out


def boxes_overlap(xy1, h1, size1, xy2, h2, size2) -> np.ndarray:
    """Separating-axis test of oriented boxes, elementwise: centres ``xy [..., 2]``,
    headings ``h [...]``, ``size (length, width)``. Returns bool ``[...]``."""
    d = np.asarray(xy2, float) - np.asarray(xy1, float)
    c1, s1, c2, s2 = np.cos(h1), np.sin(h1), np.cos(h2), np.sin(h2)
    hl1, hw1, hl2, hw2 = size1[0] / 2, size1[1] / 2, size2[0] / 2, size2[1] / 2
    sep = np.zeros(d.shape[:-1], bool)
    for ax, ay in ((c1, s1), (-s1, c1), (c2, s2), (-s2, c2)):
        dist = np.abs(d[..., 0] * ax + d[..., 1] * ay)
        e1 = hl1 * np.abs(c1 * ax + s1 * ay) + hw1 * np.abs(-s1 * ax + c1 * ay)
        e2 = hl2 * np.abs(c2 * ax + s2 * ay) + hw2 * np.abs(-s2 * ax + c2 * ay)
        sep |= dist > e1 + e2
    return ~sep


def mode_overlaps(jp: JointPrediction, start: np.ndarray, heading0: np.ndarray,
                  sizes) -> np.ndarray:
    """``[J]`` bool: whether joint mode j puts two agents' boxes over one another at some
    step (``start [A, 2]``, ``heading0 [A]``: the agents' present positions and headings;
    ``sizes [A]`` of (length, width))."""
    return modes_overlap(jp.modes, start, heading0, sizes)


def mode_headings(modes: np.ndarray, start: np.ndarray, heading0: np.ndarray) -> np.ndarray:
    """``[J, A, T]``: :func:`headings` of joint modes ``modes [J, A, T, 2]`` from the agents'
    present positions ``start [A, 2]`` and headings ``heading0 [A]``."""
    j = len(modes)
    return headings(np.broadcast_to(start, (j, *start.shape)), modes,
                    np.broadcast_to(heading0, (j, len(heading0))))


def modes_overlap(modes: np.ndarray, start: np.ndarray, heading0: np.ndarray,
                  sizes, pairs=None) -> np.ndarray:
    """:func:`mode_overlaps` of bare joint modes ``modes [J, A, T, 2]``, over the agent
    ``pairs`` ``[(a, b), ...]`` given (None: every two agents)."""
    h = mode_headings(modes, start, heading0)
    hit = np.zeros(len(modes), bool)
    if pairs is None:
        pairs = [(a, b) for a in range(modes.shape[1]) for b in range(a)]
    for a, b in pairs:
        hit |= boxes_overlap(modes[:, a], h[:, a], sizes[a], modes[:, b], h[:, b],
                             sizes[b]).any(-1)
    return hit


def joint_nll(jp: JointPrediction, gt: np.ndarray) -> float:
    """Nats per agent-step of ``gt [A, T, 2]`` under all of ``jp``'s modes."""
    m2, det = M.mahalanobis2(gt[None] - jp.modes, jp.covs)  # [J, A, T]
    log_mode = np.log(np.maximum(jp.probs, 1e-300)) + (
        -0.5 * (m2 + np.log(det)) - M.LOG_2PI).sum((1, 2))
    top = log_mode.max()
    return float(-(top + np.log(np.exp(log_mode - top).sum())) / (gt.shape[0] * gt.shape[1]))


def joint_scores(jp: JointPrediction, gt: np.ndarray, final_heading: np.ndarray,
                 final_speed: np.ndarray, start: np.ndarray, heading0: np.ndarray, sizes,
                 k: int = JOINT_K) -> dict:
    """The module's metrics of one window: ``gt [A, T, 2]``, the truth's final heading
    and speed ``[A]``, the agents' present ``start [A, 2]`` and ``heading0 [A]``, their
    ``sizes``. Keys ``minJointADE{k}``, ``minJointFDE{k}``, ``jointMR{k}``, ``overlap_rate``,
    ``nll``."""
    best = jp.top(k)
    d = np.linalg.norm(best.modes - gt[None], axis=-1)  # [k, A, T]
    miss = _joint_miss(best.modes[:, :, -1], gt[:, -1], final_heading, final_speed)
    top1 = JointPrediction(best.modes[:1], np.ones(1), best.covs[:1], jp.dt, jp.t0)
    return {f"minJointADE{k}": float(d.mean((1, 2)).min()),
            f"minJointFDE{k}": float(d[..., -1].mean(1).min()),
            f"jointMR{k}": float(miss),
            "overlap_rate": float(mode_overlaps(top1, start, heading0, sizes)[0]),
            "nll": joint_nll(best, gt)}


def _joint_miss(final: np.ndarray, gt_final: np.ndarray, heading: np.ndarray,
                speed: np.ndarray) -> bool:
    """Whether no joint mode has every agent inside its thresholds: ``final [k, A, 2]``,
    ``gt_final [A, 2]``, ``heading``, ``speed [A]``."""
    err = final - gt_final[None]
    c, s = np.cos(heading)[None], np.sin(heading)[None]
    lon = np.abs(err[..., 0] * c + err[..., 1] * s)
    lat = np.abs(-err[..., 0] * s + err[..., 1] * c)
    hit = (lat <= 1.0) & (lon <= M.miss_threshold(speed)[None])  # [k, A]
    return not bool(hit.all(1).any())
