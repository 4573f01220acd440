import numpy as np
import pytest

from data.errors import MapError
from data.mapmatch import centerline_path, lane_sequence, match_points
from data.maps import load_map, parse_speed_limit
from data.plotting import plot_map, save
from data.synthetic import CENTER, SyntheticConfig, build_map, route


def test_synthetic_map_round_trips_through_osm(tmp_path, synthetic_scene):
    synthetic_scene.write(tmp_path)
    loaded = load_map(tmp_path / "maps" / "SYN_Roundabout.osm")
    orig = synthetic_scene.road_map
    assert len(loaded.lanes) == len(orig.lanes) == 16
    assert len(loaded.rules) == 4
    np.testing.assert_allclose(loaded.bounds(), orig.bounds(), atol=1e-3)
    # Each yielding lanelet is an entry: its centerline ends on the ring.
    r = SyntheticConfig().ring_radius_m
    for rule in loaded.rules:
        (y,) = rule.yielding
        end = loaded.lane(y).centerline[-1]
        assert np.hypot(*(end - CENTER)) == pytest.approx(r, abs=0.05)
        (row,) = rule.right_of_way
        ring = loaded.lane(row).centerline
        np.testing.assert_allclose(np.hypot(*(ring - CENTER).T), r, atol=0.05)


def test_drivable_area(synthetic_scene):
    m = synthetic_scene.road_map
    r = SyntheticConfig().ring_radius_m
    assert m.drivable(np.array([[CENTER[0] + r, CENTER[1] + 0.3]])).all()
    assert not m.drivable(CENTER[None]).any()  # the central island
    assert not m.drivable(CENTER[None] + 200).any()


def test_speed_limits():
    assert parse_speed_limit("25mph") == pytest.approx(11.176)
    assert parse_speed_limit("50kmh") == pytest.approx(13.889, abs=1e-3)
    assert parse_speed_limit("fast") is None


def test_map_matching_recovers_the_route():
    m = build_map(SyntheticConfig())
    path = route(m, 0, 2)
    matched = centerline_path(m, path)
    assert matched is not None
    assert matched[1] == [9, 2, 3, 4, 15]
    assert matched[0].length == pytest.approx(path.length, rel=1e-3)
    s = np.arange(0, path.length, 1.0)
    ids = match_points(m, path.xy(s), path.heading(s))
    assert lane_sequence(ids)[:4] == [9, 2, 3, 4] and lane_sequence(ids)[-1] == 15
    # Driving the wrong way matches nothing.
    assert np.all(match_points(m, path.xy(s), path.heading(s) + np.pi) == -1)


def test_off_map_route_has_no_centerline_path():
    m = build_map(SyntheticConfig())
    from data.refpath import ReferencePath
    off = ReferencePath(np.array([[0.0, 0.0], [50.0, 0.0]]))
    assert centerline_path(m, off) is None


def test_bad_map_files(tmp_path):
    with pytest.raises(MapError, match="not found"):
        load_map(tmp_path / "missing.osm")
    bad = tmp_path / "bad.osm"
    bad.write_text("this is not xml")
    with pytest.raises(MapError):
        load_map(bad)


def test_map_plot_headless(tmp_path, synthetic_scene):
    out = save(plot_map(synthetic_scene.road_map), tmp_path / "map.png")
    assert out.stat().st_size > 10_000


@pytest.mark.parametrize("scenario", ["DR_USA_Roundabout_FT", "DR_USA_Roundabout_EP"])
def test_real_maps(interaction_root, scenario, tmp_path):
    m = load_map(interaction_root / "maps" / f"{scenario}.osm")
    assert len(m.lanes) > 20 and m.rules and m.speed_limit_mps > 5
    x0, x1, y0, y1 = m.bounds()
    assert 800 < x0 < x1 < 1200 and 800 < y0 < y1 < 1200  # projected like the tracks
    kinds = {ln.type for ln in m.lines}
    assert {"curbstone", "virtual"} <= kinds
    save(plot_map(m), tmp_path / "real.png")
