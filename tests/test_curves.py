"""The turns' speed limit in the one game (issue 31): curvature along a path, the speed
envelope with its braking, and plans, roll-outs and best responses that keep to it."""

import math

import numpy as np
import pytest

from data.refpath import ReferencePath
from data.rules import STOP_DECEL_MPS2
from phmcts.commands.cli import main
from planner.game.config import PlannerConfig
from planner.game.curves import curve_speeds, speed_envelope
from planner.game.dynamics import advance
from planner.game.game import Agent, game_arrays
from planner.search.extraction import replay
from planner.search.plan import plan
from planner.values.best_response import best_response

R = 10.0  # the turn's radius, m


def _turn(straight=40.0, radius=R, left=True) -> ReferencePath:
    """East for ``straight`` m, a quarter turn of ``radius``, north (south) for 40 m."""
    a = np.linspace(0.0, 40.0 * (straight / 40.0), 161)
    first = np.stack([a, np.zeros_like(a)], 1)
    sign = 1.0 if left else -1.0
    phi = np.linspace(0.0, math.pi / 2, 60)[1:]
    arc = np.stack([straight + radius * np.sin(phi), sign * radius * (1 - np.cos(phi))], 1)
    b = np.linspace(0.0, 40.0, 161)[1:]
    last = np.stack([np.full_like(b, straight + radius), sign * (radius + b)], 1)
    return ReferencePath(np.concatenate([first, arc, last]))


def _far_opponent() -> Agent:
    line = np.stack([np.full(201, 300.0), np.linspace(-200.0, 0.0, 201)], 1)
    return Agent(ReferencePath(line), 10.0, 5.0, 4.6, 1.8, 0.5, 15.0)


def test_curvature_is_one_over_the_radius_signed_by_the_turn():
    for left in (True, False):
        p = _turn(left=left)
        mid = 40.0 + math.pi * R / 4  # the turn's middle
        k = p.curvature(np.array([20.0, mid, p.length - 10.0]))
        assert k[0] == pytest.approx(0.0, abs=1e-6)
        assert k[1] == pytest.approx((1 if left else -1) / R, rel=0.02)
        assert k[2] == pytest.approx(0.0, abs=1e-6)


def test_the_envelope_brakes_to_each_curve_speed_and_frees_a_fast_start():
    ds, vmax, a_lat, b = 0.25, 15.0, 3.0, STOP_DECEL_MPS2
    kappa = np.zeros(400)
    kappa[200:260] = 1 / R  # a turn from 50 m to 65 m
    vc = math.sqrt(a_lat * R)
    assert curve_speeds(kappa, vmax, a_lat)[230] == pytest.approx(vc)
    assert np.all(curve_speeds(kappa, vmax, math.inf) == vmax)
    e = speed_envelope(kappa, ds, vmax, a_lat, b)
    assert np.all(e[200:260] == pytest.approx(vc))
    s = np.arange(200) * ds
    want = np.minimum(vmax, np.sqrt(vc ** 2 + 2 * b * (50.0 - s)))
    assert np.allclose(e[:200], want)
    assert np.all(e[260:] == vmax)  # nothing ahead after the turn
    fast = speed_envelope(kappa, ds, vmax, a_lat, b, s0=40.0, v0=14.0)
    k = np.arange(400) * ds
    brake = np.sqrt(np.maximum(14.0 ** 2 - 2 * b * (k - 40.0), 0.0))
    assert np.all(fast[160:] >= brake[160:] - 1e-9) and fast[170] > e[170]
    inside = speed_envelope(kappa, ds, vmax, a_lat, b, s0=55.1, v0=8.0)  # between samples
    k0 = int(55.1 / ds)
    assert min(inside[k0], inside[k0 + 1]) >= 8.0 > e[k0]  # the start itself is allowed
    with pytest.raises(ValueError):
        speed_envelope(kappa, ds, vmax, 0.0, b)
    with pytest.raises(ValueError):
        PlannerConfig(lateral_accel_mps2=0.0)


def _lateral(agent, accels, path, cfg, fine=10) -> float:
    """The most lateral acceleration (m/s^2) of ``agent`` driving ``accels [N]`` from its
    start, at ``fine`` points a step (the game tests its sub-steps)."""
    s, v, worst = agent.s0, agent.v0, 0.0
    for a in accels:
        for k in range(1, fine + 1):
            sk, vk = advance(s, v, a, cfg.dt * k / fine, agent.vmax)
            worst = max(worst, vk ** 2 * abs(float(path.curvature(sk))))
        s, v = advance(s, v, a, cfg.dt, agent.vmax)
    return worst


TURN_END = 40.0 + math.pi * R / 2


@pytest.mark.parametrize("a_lat, s0, v0", [
    (3.0, 15.0, 12.0),  # 12 m/s, 25 m before the turn: brake into it
    (3.0, TURN_END - 3.0, math.sqrt(3.0 * R) - 0.3),  # near its end: speed out of it
    (math.inf, 15.0, 12.0)])
def test_plans_and_best_responses_take_the_turn_within_the_limit(a_lat, s0, v0):
    cfg = PlannerConfig(lateral_accel_mps2=a_lat)
    path = _turn()
    ego = Agent(path, s0, v0, 4.6, 1.8, 1.0, 15.0)
    agents = [ego, _far_opponent()]
    g = game_arrays(agents, cfg)
    res = plan(agents, cfg, "ph-mcts", None, "none", 3000, 0)
    seq = [[cfg.actions.index(x) for x in res.actions[i]] for i in range(2)]
    assert replay(g, cfg, seq)[0]
    worst = _lateral(ego, res.actions[0], path, cfg)
    if math.isinf(a_lat):  # the paper's game keeps its speed into the turn
        assert worst > 6.0
    else:  # at every point, not only the steps' ends
        assert worst <= a_lat * 1.01
        assert s0 < 40.0 or sum(res.actions[0]) > 0  # it does speed out of the turn
    if s0 > 40.0:
        return
    keep = [cfg.actions.index(0.0)] * cfg.horizon
    assert replay(g, cfg, [keep, keep])[0] is math.isinf(a_lat)  # 12 m/s into the turn
    # the turning car as the follower: its exact best response keeps to the limit too
    follower = game_arrays(agents[::-1], cfg)
    br = best_response(follower, cfg, keep)
    answer = [cfg.actions.index(x) for x in br.opponent_actions]
    ok, states, _ = replay(follower, cfg, [keep, answer])
    assert ok and br.opponent_value > 0
    worst = _lateral(ego, br.opponent_actions, path, cfg)
    assert (worst > 6.0) if math.isinf(a_lat) else (worst <= a_lat * 1.01)


@pytest.mark.parametrize("s0", [45.0, 45.1, 45.2499])  # on a sample, and between two
def test_a_start_above_the_envelope_may_brake_at_the_stop_deceleration(s0):
    cfg = PlannerConfig()
    ego = Agent(_turn(), s0, 9.0, 4.6, 1.8, 1.0, 15.0)  # in the turn at 9 m/s
    g = game_arrays([ego, _far_opponent()], cfg)
    brake = cfg.actions.index(-STOP_DECEL_MPS2)
    seq = [[brake] * cfg.horizon, [cfg.actions.index(0.0)] * cfg.horizon]
    assert replay(g, cfg, seq)[0]
    gentle = [[cfg.actions.index(-1.0)] * cfg.horizon, seq[1]]
    assert not replay(g, cfg, gentle)[0]
    res = plan([ego, _far_opponent()], cfg, "ph-mcts", None, "none", 2000, 0)
    assert res.actions[0][0] == -STOP_DECEL_MPS2  # the one safe first move


def test_bad_lateral_accel_is_one_line_exit_2(capsys):
    assert main(["plan", "--lateral-accel", "0", "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lateral" in err[0]
