"""The INTERPRET multi-agent track's metrics of one case (issue 47), as its README and
``calculate_collision.py`` define them (interaction-dataset/INTERPRET_challenge_multi-agent).

A case's joint prediction is ``modes [K, N, T, 2]`` (K ≤ 6 joint modes of its N agents,
T = 30 steps of 0.1 s) with headings ``yaw [K, N, T]``; only the scored agents (all
but the case's interesting agent, :attr:`data.cases.Case.scored`) enter any metric:

* ``minJointADE`` / ``minJointFDE``: the least over the modes of the mean over the scored
  agents (and steps) of the displacement from the truth;
* ``cross_collision_rate``: the share of the K modes in which some two scored agents
  collide at some step; a vehicle is a row of circles along its heading (2 under 4 m
  long, 3 under 8 m, 5 beyond; radius unused), and two collide where any two of their
  circles' centres are closer than ``(w_1 + w_2) / sqrt(3.8)``;
* ``minJointMR``: per mode the share of scored agents whose final position misses the
  truth's (rotated into the truth's final heading: laterally beyond 1 m or
  longitudinally beyond 1 m under 1.4 m/s, 2 m over 11 m/s and linearly between, by the
  agent's own final speed in the truth: :func:`data.metrics.miss_threshold`); the least
  over the modes;
* ``consistent_minJointMR``: the same least over the modes without a cross collision, 1
  where every mode has one.

Two readings of the README are this module's choices, said in the design docs: the
longitudinal threshold's middle piece is printed there as ``1 + (v - 1.4) / (v - 11)``,
which runs below 1 and diverges at 11 m/s; the linear ramp from 1 to 2 m between its
ends is what the two end pieces and the words ("a larger threshold" at high speed)
describe, and what the single-agent track's code uses. The speed is each scored agent's
own (the README's "the ego agent's ground truth" is read as the agent being scored).
The track asks for predicted yaw; predictors here give positions, so a mode's heading
is its direction of motion (:func:`data.joint_metrics.headings`), the present heading
held while it stands.
"""

from __future__ import annotations

import numpy as np

from .cases import HISTORY
from .joint_metrics import mode_headings
from .metrics import miss_threshold

METRICS = ("minJointADE", "minJointFDE", "cross_collision_rate", "minJointMR",
           "consistent_minJointMR")


def circles(xy: np.ndarray, yaw: np.ndarray, length: float, width: float) -> np.ndarray:
    """``[..., 5, 2]``: a vehicle's circle centres at positions ``xy [..., 2]`` and headings
    ``yaw [...]`` (``calculate_collision.return_circle_list``), padded with NaN to 5."""
    d = np.stack([np.cos(yaw), np.sin(yaw)], -1) * (length - width) / 2  # [..., 2]
    offsets = (-1.0, 1.0) if length < 4 else (0.0, -1.0, 1.0) if length < 8 \
        else (0.0, -1.0, 1.0, -0.5, 0.5)
    out = np.full((*xy.shape[:-1], 5, 2), np.nan)
    for i, f in enumerate(offsets):
        out[..., i, :] = xy + f * d
    return out


def collision_threshold(w1: float, w2: float) -> float:
    """``calculate_collision.return_collision_threshold``."""
    return (w1 + w2) / np.sqrt(3.8)


def cross_collisions(modes: np.ndarray, yaw: np.ndarray, sizes: np.ndarray,
                     among: np.ndarray) -> np.ndarray:
    """``[K]`` bool: whether some two agents of ``among [N]`` collide at some step of each
    joint mode (``modes [K, N, T, 2]``, ``yaw [K, N, T]``, ``sizes [N, 2]``)."""
    idx = np.flatnonzero(among)
    c = {i: circles(modes[:, i], yaw[:, i], *sizes[i]) for i in idx}  # [K, T, 5, 2]
    hit = np.zeros(len(modes), bool)
    for a, i in enumerate(idx):
        for j in idx[a + 1:]:
            d = np.linalg.norm(c[i][:, :, :, None] - c[j][:, :, None], axis=-1)
            with np.errstate(invalid="ignore"):
                close = d < collision_threshold(sizes[i][1], sizes[j][1])
            hit |= close.any(axis=(1, 2, 3))
    return hit


def case_scores(modes: np.ndarray, case) -> dict:
    """The metrics (module docstring) of ``modes [K, N, T, 2]`` for a
    :class:`data.cases.Case` (``K`` ≤ 6; its agents in the case's order)."""
    s = case.scored
    gt = case.future[s]  # [n, T, 2]
    m = modes[:, s]
    err = np.linalg.norm(m - gt[None], axis=-1)  # [K, n, T]
    yaw = mode_headings(modes, *case.present[:2])
    crash = cross_collisions(modes, yaw, case.sizes, s)
    h, v = case.psi[s, -1], case.speed[s, -1]
    e = m[:, :, -1] - gt[None, :, -1]  # [K, n, 2]
    lon = np.abs(e[..., 0] * np.cos(h) + e[..., 1] * np.sin(h))
    lat = np.abs(-e[..., 0] * np.sin(h) + e[..., 1] * np.cos(h))
    mr = ((lat > 1.0) | (lon > miss_threshold(v))).mean(1)  # [K]
    return {"minJointADE": float(err.mean((1, 2)).min()),
            "minJointFDE": float(err[..., -1].mean(1).min()),
            "cross_collision_rate": float(crash.mean()),
            "minJointMR": float(mr.min()),
            "consistent_minJointMR": float(mr[~crash].min()) if (~crash).any() else 1.0}


def truth_collides(case) -> bool:
    """Whether the recorded futures themselves cross-collide by the track's circles (how
    strict the rule is on real driving)."""
    gt = case.future[None]
    yaw = case.psi[None, :, HISTORY:]
    return bool(cross_collisions(gt, yaw, case.sizes, case.scored)[0])
