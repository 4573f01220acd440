import numpy as np
import pytest

from data.errors import DataError
from data.refpath import ReferencePath, longitudinal_states, path_from_positions


def _circle(r=20.0, n=400, turns=0.9):
    a = np.linspace(0, 2 * np.pi * turns, n)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def test_arc_length_and_pose_of_a_straight_line():
    p = ReferencePath(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0]]))
    assert p.length == pytest.approx(11.0)
    np.testing.assert_allclose(p.xy(2.5), [1.5, 2.0])
    np.testing.assert_allclose(p.xy([-1.0, 99.0]), [[0, 0], [3, 10]])  # clamped
    assert p.heading(8.0) == pytest.approx(np.pi / 2)
    assert p.pose(0.0)[2] == pytest.approx(np.arctan2(4, 3))


def test_projection_round_trip_with_signed_offset():
    path = path_from_positions(_circle())
    s = np.linspace(1.0, path.length - 1.0, 50)
    for offset in (-1.5, 0.0, 1.2):
        h = path.heading(s)
        pts = path.xy(s) + offset * np.stack([-np.sin(h), np.cos(h)], axis=1)
        s_back, d = path.project(pts)
        np.testing.assert_allclose(s_back, s, atol=0.05)
        np.testing.assert_allclose(d, offset, atol=0.05)  # left of travel is positive


def test_projection_with_hint_follows_the_right_lap():
    # A path that passes through the same region twice (1.5 turns of a spiral).
    a = np.linspace(0, 3 * np.pi, 600)
    r = 20 + 0.2 * a
    path = ReferencePath(np.stack([r * np.cos(a), r * np.sin(a)], axis=1))
    q = path.xy(path.length * 0.9)
    s_hint, _ = path.project(q, s_hint=path.length * 0.9, window_m=5)
    assert s_hint == pytest.approx(path.length * 0.9, abs=0.05)


def test_smoothing_keeps_a_noisy_circle_close():
    rng = np.random.default_rng(1)
    pts = _circle() + rng.normal(0, 0.05, (400, 2))
    path = path_from_positions(pts)
    r = np.hypot(*path.points.T)
    assert np.all(np.abs(r[5:-5] - 20.0) < 0.1)
    np.testing.assert_allclose(np.diff(path.s), 0.5, rtol=2e-3)
    np.testing.assert_allclose(path.points[0], pts[0], atol=0.1)


def test_stationary_vehicle_has_no_path():
    with pytest.raises(DataError, match="barely moves"):
        path_from_positions(np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05]]))
    with pytest.raises(DataError):
        ReferencePath(np.array([[0.0, 0.0], [0.0, 0.0]]))


def test_longitudinal_states():
    t = np.arange(50) * 0.1
    xy = np.stack([5 * t + 0.5 * t ** 2, np.zeros_like(t)], axis=1)
    v = np.stack([5 + t, np.zeros_like(t)], axis=1)
    path = path_from_positions(xy)
    s, speed = longitudinal_states(path, xy, v)
    np.testing.assert_allclose(s, xy[:, 0] - xy[0, 0], atol=0.05)
    np.testing.assert_allclose(speed, 5 + t, atol=1e-6)
    _, back = longitudinal_states(path, xy, -v)
    assert np.all(back == 0)  # reversing is clipped to the state space v >= 0
