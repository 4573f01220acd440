"""What each driver achieved in a closed loop, from the recorded steps (issue 44).

One function, :func:`agent_outcomes`, reads a :class:`planner.loop.SimResult` (any M)
and returns, per planned agent, the figures a planner is judged by; :func:`pair_outcome`
names them for the pair (``ego_*``, ``opponent_*``) as every loop record carries them.
Every step ``k`` below is an *executed* 0.1 s step: the acceleration ``a_k`` applied from
state ``k`` to state ``k + 1`` (``n - 1`` of them for ``n`` recorded states).

* **Realised reward** at the agent's *true* gamma, as the game scores a plan but over
  what was driven: egoism ``E_i = sum_k (sim_dt / dt) [theta_c exp(-alpha a_k^2) +
  theta_p (1 - exp(-beta v_{k+1}^2))]`` (the game's step features, each 0.1 s step
  weighted by its share of a planning step ``dt``; undiscounted, no horizon tail), and
  ``R_i = gamma_i E_i + (1 - gamma_i) mean_{j != i} E_j`` (:func:`planner.game.rewards`).
  ``welfare`` is the sum of the egoisms. Units: the game's reward units (a car cruising
  at 10 m/s with a = 0 earns about 0.2 (1 + 0.86) = 0.37 a step, 30 over 8 s). A sum
  over the loop's steps: compare loops of one length (the experiments' beliefs share
  the start and the duration; a loop ends early only at a path's or a recording's end).
* **Time to clear** the conflict: the first recorded time at which the agent's rear has
  passed its interaction point (``s - length / 2 >= s_ip``), None if it never did.
* **Progress**: metres along its path from the first state to the last.
* **Comfort**: the largest and RMS ``|a_k|`` (m/s^2) and jerk ``(a_k - a_{k-1}) /
  sim_dt`` (m/s^3), over the executed steps, of the acceleration the car *achieved*,
  ``a_k = (v_{k+1} - v_k) / sim_dt`` (:func:`achieved`: the applied one but where the
  speed was held at 0 or at its top): what a passenger feels, and what the recorded
  humans' figures are read from (their speeds).
* **Time to collision** (:func:`min_ttc_s`): at every recorded step, both boxes moved on
  at their current speed along their current heading (constant velocity, nuPlan's
  projection, its 3 s in 0.1 s steps) for up to :data:`TTC_HORIZON_S`; the first time they
  overlap. The minimum over the loop, with the other planned agents and with the
  replayed traffic apart; None where no projection met within the horizon; 0 in
  contact.
* **Collisions and fault**: contacts with the other planned agents (the first step their
  boxes overlap) and with the traffic (:class:`planner.loop.loop_traffic.TrafficWorld`'s
  contacts), each *at fault* by the traffic's rule: not when the other ran into it from
  behind (its centre behind this one's rear) nor when it stood (below ``STOPPED_MPS``).
* **Lateral acceleration**: the largest ``v^2 |kappa(s)|`` (:meth:`SimResult.
  max_lateral_accel`'s estimator).
"""

from __future__ import annotations

import numpy as np

from ..game.config import PlannerConfig
from ..game.game import rewards
from .loop_traffic import contact_kind

TTC_HORIZON_S = 3.0
TTC_STEP_S = 0.1
AGENT_METRICS = ("realised_reward", "egoism", "time_to_clear_s", "progress_m",
                 "max_abs_accel", "rms_accel", "max_abs_jerk", "rms_jerk",
                 "min_ttc_traffic_s", "collisions", "at_fault", "max_lateral_accel_mps2")
"""The per-agent figures of :func:`agent_outcomes` (and :func:`pair_outcome`'s
``ego_`` / ``opponent_`` names)."""


def executed(res) -> tuple[np.ndarray, np.ndarray]:
    """``(a [k, M], v_next [k, M])``: the accelerations applied and the speeds they
    reached, over the ``k = n - 1`` executed steps of ``res``."""
    k = len(res.t) - 1
    return np.asarray(res.a[:k], dtype=float), np.asarray(res.v[1:k + 1], dtype=float)


def achieved(res, sim_dt: float) -> np.ndarray:
    """``[k, M]``: the accelerations the cars achieved over the ``k = n - 1`` executed
    steps of ``res``, ``(v_{k+1} - v_k) / sim_dt`` (m/s^2)."""
    return np.diff(np.asarray(res.v, dtype=float), axis=0) / sim_dt


def step_egoism(a, v_next, cfg: PlannerConfig, sim_dt: float) -> np.ndarray:
    """The egoism of executed steps (module docstring): ``(sim_dt / dt) [theta_c
    exp(-alpha a^2) + theta_p (1 - exp(-beta v_next^2))]`` elementwise over ``a [...]``
    (m/s^2 applied) and ``v_next [...]`` (m/s reached)."""
    a, v1, r = np.asarray(a, float), np.asarray(v_next, float), cfg.reward
    feat = r.theta[0] * np.exp(-r.alpha * a ** 2) + r.theta[1] * (1 - np.exp(-r.beta * v1 ** 2))
    return feat * (sim_dt / cfg.dt)


def realised_egoism(res, cfg: PlannerConfig, sim_dt: float) -> np.ndarray:
    """``[M]``: each agent's egoism over what it drove (see the module docstring)."""
    return step_egoism(*executed(res), cfg, sim_dt).sum(axis=0)


def _corners_axes(xy: np.ndarray, h: np.ndarray, half) -> tuple[np.ndarray, np.ndarray]:
    """``(corners [..., 4, 2], axes [..., 2, 2])`` of boxes centred at ``xy [..., 2]``
    with heading ``h [...]`` and half sizes ``half = (length / 2, width / 2)`` (arrays
    broadcasting with ``h``)."""
    c, s = np.cos(h), np.sin(h)
    fwd = np.stack([c, s], -1)
    left = np.stack([-s, c], -1)
    hl, hw = (np.asarray(x, dtype=float)[..., None] for x in half)
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=float)
    corners = (xy[..., None, :] + signs[:, 0, None] * (hl * fwd)[..., None, :]
               + signs[:, 1, None] * (hw * left)[..., None, :])
    return corners, np.stack([fwd, left], -2)


def overlap(xy1, h1, half1, xy2, h2, half2) -> np.ndarray:
    """``[...]`` bool: whether two oriented boxes overlap (separating axes; touching
    counts), elementwise over broadcast shapes; NaN poses never overlap. The test of
    :func:`planner.game.safety.boxes_overlap` (one pair, compiled, for the search) over
    arrays, for a loop's thousands of projected poses at once (tests/test_outcomes.py
    holds the two to the same answers)."""
    c1, ax1 = _corners_axes(np.asarray(xy1, float), np.asarray(h1, float), half1)
    c2, ax2 = _corners_axes(np.asarray(xy2, float), np.asarray(h2, float), half2)
    c1, c2 = np.broadcast_arrays(c1, c2)
    hit = np.all(np.isfinite(c1), axis=(-2, -1)) & np.all(np.isfinite(c2), axis=(-2, -1))
    for axes in (ax1, ax2):
        axes = np.broadcast_to(axes, c1.shape[:-2] + (2, 2))
        for j in range(2):
            u = axes[..., j, :][..., None, :]
            p1, p2 = (c1 * u).sum(-1), (c2 * u).sum(-1)
            hit &= (p1.min(-1) <= p2.max(-1)) & (p2.min(-1) <= p1.max(-1))
    return hit


def min_ttc_s(a, b, horizon_s: float = TTC_HORIZON_S,
              step_s: float = TTC_STEP_S) -> float | None:
    """The least time to collision over the recorded steps of two vehicles ``a`` and
    ``b``, each ``(xy [n, 2], heading [n], speed [n] m/s, (half length, half width))``;
    None if no constant-velocity projection overlaps within ``horizon_s``."""
    tau = np.arange(0.0, horizon_s + 1e-9, step_s)
    (xy1, h1, v1, half1), (xy2, h2, v2, half2) = a, b
    xy1, xy2 = np.asarray(xy1, float), np.asarray(xy2, float)
    h1, h2, v1, v2 = (np.asarray(x, float) for x in (h1, h2, v1, v2))
    reach = (np.abs(v1) + np.abs(v2)) * horizon_s + 2 * (np.hypot(*half1) + np.hypot(*half2))
    near = np.flatnonzero(np.hypot(*(xy1 - xy2).T) <= reach)  # NaN: never near
    if len(near) == 0:
        return None
    d1 = np.stack([np.cos(h1[near]), np.sin(h1[near])], -1) * v1[near, None]
    d2 = np.stack([np.cos(h2[near]), np.sin(h2[near])], -1) * v2[near, None]
    p1 = xy1[near, None] + tau[None, :, None] * d1[:, None]
    p2 = xy2[near, None] + tau[None, :, None] * d2[:, None]
    # only poses whose bounding circles meet can overlap: the boxes' test on those alone
    close = np.hypot(*np.moveaxis(p1 - p2, -1, 0)) <= np.hypot(*half1) + np.hypot(*half2)
    hit = np.zeros(close.shape, bool)  # [k, T]
    if close.any():
        hh1, hh2 = (np.broadcast_to(h[near, None], close.shape) for h in (h1, h2))
        hit[close] = overlap(p1[close], hh1[close], half1, p2[close], hh2[close], half2)
    first = np.where(hit.any(1), hit.argmax(1), len(tau))
    best = int(first.min())
    return None if best == len(tau) else round(float(tau[best]), 3)


def _traffic_speeds(xy: np.ndarray, sim_dt: float) -> np.ndarray:
    """``[n, V]``: the replayed vehicles' speeds by finite differences of ``xy [n, V,
    2]`` (forward, the last step backward; NaN where absent)."""
    if len(xy) < 2:
        return np.zeros(xy.shape[:2])
    d = np.hypot(*np.moveaxis(np.diff(xy, axis=0), -1, 0)) / sim_dt
    return np.concatenate([d, d[-1:]], axis=0)


def _fault(res, i: int, j: int, k: int, half) -> bool:
    """Whether agent ``i`` is at fault for touching agent ``j`` at step ``k``
    (:func:`planner.loop.loop_traffic.contact_kind`, the traffic's rule)."""
    pose = (*res.xy[k, i], res.heading[k, i])
    return contact_kind(pose, half[i][0], res.v[k, i], res.xy[k, j]) == "at_fault"


def _pair_contacts(res, half) -> list[tuple[int, int, int]]:
    """``[(i, j, k)]``: each pair of planned agents whose boxes touch, at the first step."""
    out = []
    m = res.xy.shape[1]
    for i in range(m):
        for j in range(i):
            hit = overlap(res.xy[:, i], res.heading[:, i], half[i],
                          res.xy[:, j], res.heading[:, j], half[j])
            if hit.any():
                out.append((i, j, int(np.argmax(hit))))
    return out


def agent_outcomes(res, agents, cfg: PlannerConfig, sim_dt: float, *,
                   s_ip=None) -> list[dict]:
    """Per planned agent (``agents [M]``: :class:`planner.game.Agent` s with the true
    gammas, sizes and paths, in the loop's order), the figures :data:`AGENT_METRICS`
    (see the module docstring); ``res``: the loop's :class:`SimResult`, or any
    :class:`planner.loop.sim_record.LoopStates` (a recording) with ``s_ip [M]``, each
    agent's arc length at its interaction point (a SimResult's own by default)."""
    m = len(agents)
    s_ip = res.s_ip if s_ip is None else s_ip
    contacts_tr = getattr(res, "traffic_outcome", {}).get("traffic_contacts", [])
    half = [(ag.length / 2, ag.width / 2) for ag in agents]
    eg = realised_egoism(res, cfg, sim_dt)
    rew = rewards(eg, np.array([ag.gamma for ag in agents], dtype=float))
    a = achieved(res, sim_dt)
    jerk = np.diff(a, axis=0) / sim_dt
    contacts = _pair_contacts(res, half)
    tr_v = _traffic_speeds(res.traffic_xy, sim_dt)
    out = []
    for i, ag in enumerate(agents):
        cleared = np.flatnonzero(res.s[:, i] - ag.length / 2 >= s_ip[i])
        mine = [(j if i == i2 else i2, k) for i2, j, k in contacts if i in (i2, j)]
        tr = [c for c in contacts_tr if c[0] == i]
        ttc_tr = [min_ttc_s(_mover(res, i, half), (
            res.traffic_xy[:, q], res.traffic_heading[:, q], tr_v[:, q],
            tuple(res.traffic_size[q] / 2))) for q in range(len(res.traffic_ids))]
        ttc_tr = [x for x in ttc_tr if x is not None]
        out.append({
            "realised_reward": round(float(rew[i]), 4), "egoism": round(float(eg[i]), 4),
            "time_to_clear_s": round(float(res.t[cleared[0]]), 3) if len(cleared) else None,
            "progress_m": round(float(res.s[-1, i] - res.s[0, i]), 3),
            "max_abs_accel": _round(np.abs(a[:, i]).max() if len(a) else 0.0),
            "rms_accel": _round(np.sqrt(np.mean(a[:, i] ** 2)) if len(a) else 0.0),
            "max_abs_jerk": _round(np.abs(jerk[:, i]).max() if len(jerk) else 0.0),
            "rms_jerk": _round(np.sqrt(np.mean(jerk[:, i] ** 2)) if len(jerk) else 0.0),
            "min_ttc_traffic_s": min(ttc_tr) if ttc_tr else None,
            "collisions": len(mine) + len(tr),
            "at_fault": sum(_fault(res, i, j, k, half) for j, k in mine)
            + sum(c[3] == "at_fault" for c in tr),
            "max_lateral_accel_mps2": _round(np.max(
                res.v[:, i] ** 2 * np.abs(ag.path.curvature(res.s[:, i])))),
        })
    for i in range(m):  # the least TTC with any other planned agent
        ttc = [min_ttc_s(_mover(res, i, half), _mover(res, j, half))
               for j in range(m) if j != i]
        ttc = [x for x in ttc if x is not None]
        out[i]["min_ttc_s"] = min(ttc) if ttc else None
    return out


def _mover(res, i: int, half) -> tuple:
    """Planned agent i as :func:`min_ttc_s` takes a vehicle."""
    return res.xy[:, i], res.heading[:, i], res.v[:, i], half[i]


def _round(x) -> float:
    return round(float(x), 4)


def pair_outcome(res, agents, cfg: PlannerConfig, sim_dt: float, *, s_ip=None) -> dict:
    """The pair's :func:`agent_outcomes` as flat names: ``ego_<metric>`` and
    ``opponent_<metric>``, ``welfare`` (the two egoisms' sum), ``min_ttc_s`` (between
    the two), and ``collisions`` / ``at_fault`` (the ego's; the opponent's as
    ``opponent_collisions`` / ``opponent_at_fault``)."""
    ego, opp = agent_outcomes(res, agents, cfg, sim_dt, s_ip=s_ip)
    doc = {"welfare": round(ego["egoism"] + opp["egoism"], 4), "min_ttc_s": ego["min_ttc_s"],
           "collisions": ego["collisions"], "at_fault": ego["at_fault"],
           "opponent_collisions": opp["collisions"], "opponent_at_fault": opp["at_fault"]}
    for name in AGENT_METRICS:
        if name not in ("collisions", "at_fault"):
            doc[f"ego_{name}"] = ego[name]
            doc[f"opponent_{name}"] = opp[name]
    return doc
