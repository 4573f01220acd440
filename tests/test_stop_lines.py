"""Stop lines in the one game (issue 31): the rule known at the start frame, the game
that cannot plan a car through its line without stopping, and the loops that count
``stop_violations``."""

import math
import os
from dataclasses import replace

import numpy as np
import pytest

from data import rules
from data.refpath import ReferencePath
from planner.game.config import PlannerConfig
from planner.game.game import Agent, game_arrays
from planner.game.safety import limit_after
from planner.loop.closed_loop import SimConfig, simulate
from planner.loop.sim_record import Outcome, owed_at, stop_owed
from planner.search.extraction import replay
from planner.search.plan import plan


def _line(start, direction, length=200.0):
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return ReferencePath(np.asarray(start, float) + np.outer(np.linspace(0, length, 401), d))


def _pair(stop_e=math.inf, s_e=20.0, v_e=6.0):
    """The ego eastward owing a stop at ``stop_e``; the opponent far off, northward."""
    ego = Agent(_line((-40, 0), (1, 0)), s_e, v_e, 4.6, 1.8, 0.5, 12.0, stop_e)
    opp = Agent(_line((60, -100), (0, 1)), 10.0, 6.0, 4.6, 1.8, 0.5, 12.0)
    return ego, opp


def test_the_owed_stop_reads_only_the_start_and_its_past():
    s = np.arange(0.0, 40.0, 1.0)  # one metre a frame
    v = np.full(len(s), 5.0)
    line = 30.0 + 2.3  # the front (length 4.6) on the line with the centre at 30
    assert rules.owed_stop_s(line, s, v, 10, 4.6) == pytest.approx(30.0)
    fut = v.copy()
    fut[11:] = 0.0  # the recorded future decides nothing
    assert rules.owed_stop_s(line, s, fut, 10, 4.6) == pytest.approx(30.0)
    slow = v.copy()
    slow[28] = 1.0  # at 1 m/s 2 m before the point: rolling, still owing
    assert rules.owed_stop_s(line, s, slow, 28, 4.6) == pytest.approx(30.0)
    slow[27] = 0.2  # a stop made within the zone before the start frame
    assert rules.owed_stop_s(line, s, slow, 28, 4.6) is None
    early = v.copy()
    early[20] = 0.0  # ... but not one made 10 m short of the line
    assert rules.owed_stop_s(line, s, early, 24, 4.6) == pytest.approx(30.0)
    assert rules.owed_stop_s(line, s, v, 31, 4.6) is None  # the front past the line
    # 5 m/s needs 4.2 m at the planner's strongest braking: from 27 m it is missed
    assert rules.owed_stop_s(line, s, v, 27, 4.6) is None
    assert rules.STOP_DECEL_MPS2 == -min(PlannerConfig().actions)


def test_a_car_may_pass_its_stop_point_only_after_stopping():
    cfg = PlannerConfig()
    ego, opp = _pair(stop_e=24.1, s_e=20.0, v_e=4.0)
    g = game_arrays([ego, opp], cfg)
    a = cfg.actions
    brake, keep, go = a.index(-2.0), a.index(0.0), a.index(2.0)
    opp_seq = [keep] * 5
    assert not replay(g, cfg, [[keep] * 5, opp_seq])[0]  # through at 4 m/s
    ok, states, _ = replay(g, cfg, [[brake] * 4 + [go], opp_seq])
    assert ok and states[4, 0, 1] == 0.0 and states[5, 0, 0] > 24.1  # stopped, then on
    free = game_arrays([replace(ego, stop_s=math.inf), opp], cfg)
    assert replay(free, cfg, [[keep] * 5, opp_seq])[0]  # no line: through is fine
    # a stop 5 m short of the point does not count; one 1 m short does
    assert limit_after(g, 0, 24.1, 19.1, 0.0) == 24.1
    assert limit_after(g, 0, 24.1, 23.1, 0.0) == g.length[0]
    assert limit_after(g, 0, 24.1, 23.1, 1.0) == 24.1  # rolling at 1 m/s is no stop


def test_the_planner_stops_for_its_line_and_plans_through_without_one():
    cfg = PlannerConfig()
    for stop, through in ((30.0, False), (math.inf, True)):
        ego, opp = _pair(stop_e=stop)
        res = plan([ego, opp], cfg, "ph-mcts", None, "none", 3000, 0)
        seq = [[cfg.actions.index(x) for x in res.actions[i]] for i in range(2)]
        ok, states, _ = replay(game_arrays([ego, opp], cfg), cfg, seq)
        assert ok
        s, v = states[:, 0, 0], states[:, 0, 1]
        assert bool(s[-1] > 30.0) is through
        if not through:  # held at the point, or stopped within the zone before passing it
            passed = np.flatnonzero(s > stop)
            upto = passed[0] if len(passed) else len(s)
            assert upto == len(s) or np.any((v[:upto] <= rules.STOP_SPEED_MPS)
                                            & (s[:upto] >= stop - rules.STOP_ZONE_M))


def test_the_outcome_counts_a_line_passed_without_stopping():
    assert stop_owed(30.0, 31.0, 4.0) == (math.inf, True)
    assert stop_owed(30.0, 28.0, 0.3) == (math.inf, False)
    assert stop_owed(30.0, 20.0, 0.0) == (30.0, False)  # stopped too far back
    out = Outcome([(4.6, 1.8)] * 2, (100.0, 100.0), (200.0, 200.0), 50, (30.0, math.inf))
    for k, (s, v) in enumerate([(26.0, 3.0), (29.0, 3.0), (31.0, 3.0), (40.0, 3.0)]):
        out.observe(k, np.array([[s, v], [0.0, 5.0]]), [(s, 0.0, 0.0), (0.0, -50.0, 1.57)])
    assert out.stop_violations == 1 and out.owed == [math.inf, math.inf]
    assert owed_at(30.0, np.array([26.0, 29.0]), np.array([3.0, 3.0])) == 30.0
    assert owed_at(30.0, np.array([26.0, 28.0, 29.0]), np.array([3.0, 0.2, 1.0])) == math.inf


def test_the_closed_loop_stops_a_car_at_its_line_before_passing_it():
    """The loop never runs the car through its point unstopped: it comes to rest within
    the zone (it may plan no state it could not stop from before the line) and then
    drives on; without a line it drives through without stopping."""
    cfg = PlannerConfig()
    ego, opp = _pair(stop_e=30.0)
    sim = SimConfig(duration_s=6.0, iterations=2000)
    res = simulate(ego, opp, (60.0, 60.0), cfg, sim)
    assert res.stop_violations == 0 and not res.collision
    s, v = res.s[:, 0], res.v[:, 0]
    upto = np.flatnonzero(s > 30.0)[0]
    stops = np.flatnonzero(rules.stopped_at(30.0, s[:upto], v[:upto]))
    assert len(stops)
    before = slice(0, stops[0] + 1)  # until the stop: always able to make it
    assert np.all(s[before] + v[before] ** 2 / (2 * rules.STOP_DECEL_MPS2) <= 30.0 + 1e-9)
    free = simulate(replace(ego, stop_s=math.inf), opp, (60.0, 60.0), cfg, sim)
    assert free.s[-1, 0] > 30.0 and free.stop_violations == 0 and free.v[:, 0].min() > 1.0


def test_a_value_at_the_horizon_starts_a_car_at_rest():
    """Under the paper's reward a car at rest stays at rest (waiting scores N, 2.5 s of
    +1 m/s^2 4.787); with the tail (the last step's progress held N more steps) it
    drives off."""
    from planner.game.config import RewardConfig
    tail = PlannerConfig(reward=RewardConfig(tail_steps=5.0))
    assert tail.reward_scale == 5 * 2 + 5
    ego, opp = _pair(v_e=0.0)
    sim = SimConfig(duration_s=3.0, iterations=10000)
    assert simulate(ego, opp, (60.0, 60.0), PlannerConfig(), sim).s[-1, 0] < 20.5
    assert simulate(ego, opp, (60.0, 60.0), tail, sim).s[-1, 0] > 24.0


@pytest.mark.skipif(not os.environ.get("INTERACTION_ROOT"), reason="INTERACTION_ROOT not set")
def test_junction_scenes_owe_stops_and_the_loop_keeps_them():
    from phmcts.wiring import planning, sources
    from data.scene import build_scene
    fd = sources.load_file(os.environ["INTERACTION_ROOT"], "DR_USA_Intersection_MA", 0)
    owing = []
    for p in sources.mined(fd):
        scene = build_scene(fd.tracks, p, fd.road_map)
        for a in (scene.ego, scene.opponent):
            if a.stop_s is not None:
                assert a.s0 + a.v0 ** 2 / (2 * rules.STOP_DECEL_MPS2) <= a.stop_s
                owing.append(scene)
    assert len(owing) >= 3  # MA's all-way stops give the game stops to keep
    cfg = PlannerConfig()
    scene = owing[0]
    ego, opp = planning.agents(scene, 0.5, 0.5)
    assert math.isfinite(ego.stop_s) or math.isfinite(opp.stop_s)
    res = simulate(ego, opp, (scene.ego.s_ip, scene.opponent.s_ip), cfg,
                   SimConfig(duration_s=4.0, iterations=2000))
    assert res.stop_violations == 0 and not res.collision

