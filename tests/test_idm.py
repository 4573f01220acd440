"""The IDM driver (issue 46): car following with nuPlan's defaults, yielding at the
conflict point by the start frame's rules, gap acceptance and owed stops."""

import math

import pytest

from planner.game.dynamics import advance
from planner.loop.idm import IdmConfig, PairView, idm_acceleration, idm_action

CFG = IdmConfig()


def _flat(v_des: float):
    return lambda s0, s1: v_des


def _view(s, v, **kw) -> PairView:
    base = dict(s=s, v=v, length=4.6, stop_s=math.inf, s_ip=60.0, leads=True,
                other_past=-100.0, other_v=0.0, other_length=4.6, traffic_leader=None,
                envelope=_flat(10.0))
    return PairView(**(base | kw))


def test_on_a_free_road_it_accelerates_at_a_max_toward_the_desired_speed():
    assert idm_acceleration(0.0, 10.0, None, 0.0, CFG) == pytest.approx(1.0)
    assert idm_acceleration(10.0, 10.0, None, 0.0, CFG) == pytest.approx(0.0)
    assert idm_acceleration(12.0, 10.0, None, 0.0, CFG) == pytest.approx(1 - 1.2 ** 4)
    assert idm_acceleration(20.0, 10.0, None, 0.0, CFG) == -CFG.max_decel_mps2  # held
    s, v = 0.0, 0.0
    for _ in range(300):
        s, v = advance(s, v, idm_action(_view(s, v)), 0.1, 11.0)
    assert v == pytest.approx(10.0, abs=0.2)


def test_behind_a_stopped_car_it_stops_short_of_it_by_the_minimum_gap():
    s, v, car = 0.0, 10.0, 80.0  # the stopped car's rear at 80 m
    for _ in range(400):
        gap = car - s - 2.3
        s, v = advance(s, v, idm_action(_view(s, v, traffic_leader=(gap, 0.0))), 0.1, 11.0)
        assert car - s - 2.3 > 0.0  # never into it
    assert v < 0.05 and CFG.min_gap_m * 0.8 < car - s - 2.3 < CFG.min_gap_m + 1.5


def _yield_run(other_v: float, other_start: float, steps: int = 200):
    """The follower 40 m before the point, the other ``other_start`` m before its point."""
    s, v, o = 20.0, 8.0, -other_start
    trace = []
    for _ in range(steps):
        a = idm_action(_view(s, v, leads=False, other_past=o, other_v=other_v))
        s, v = advance(s, v, a, 0.1, 11.0)
        o += other_v * 0.1
        trace.append((s, v, o))
    return trace


def test_it_yields_to_the_priority_car_and_goes_once_it_has_passed():
    trace = _yield_run(other_v=3.0, other_start=20.0)  # the other reaches the point at 6.7 s
    front_at_pass = [s + 2.3 for s, v, o in trace if o <= 2.3]
    assert max(front_at_pass) <= 60.0 - CFG.clearance_m + 1e-6  # waited before the point
    assert min(v for s, v, o in trace if o <= 0) < 2.0  # slowed hard for it (from 8 m/s)
    assert trace[-1][0] > 60.0 and trace[-1][1] > 3.0  # then went


def test_a_car_far_away_or_standing_is_not_waited_for():
    far = _yield_run(other_v=0.0, other_start=30.0, steps=100)  # standing 30 m off
    assert far[-1][0] > 60.0  # it went
    slow = _yield_run(other_v=2.0, other_start=40.0, steps=100)  # 20 s away
    assert slow[-1][0] > 60.0


def test_an_owed_stop_is_kept_then_released():
    s, v, stopped = 0.0, 8.0, False
    line = 30.0
    for _ in range(300):
        owed = math.inf if stopped else line
        s, v = advance(s, v, idm_action(_view(s, v, stop_s=owed)), 0.1, 11.0)
        if not stopped:
            assert s + 2.3 <= line + CFG.min_gap_m + 1e-6
            stopped = v <= 0.5 and line - (s + 2.3) <= 3.0
    assert stopped and s > line + 10.0


@pytest.mark.parametrize("bad", [dict(min_gap_m=0.0), dict(headway_s=-1.0)])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(ValueError):
        IdmConfig(**bad)


def test_after_a_merge_the_other_is_followed_and_after_a_crossing_not():
    behind = dict(leads=False, other_past=10.0, other_v=2.0, s_ip=60.0)
    crossing = idm_action(_view(62.0, 8.0, **behind))
    merge = idm_action(_view(62.0, 8.0, merge=True, **behind))  # 3.4 m behind it
    assert crossing > 0 and merge == -CFG.max_decel_mps2
