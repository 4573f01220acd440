import numpy as np
import pytest

from data.contest import ContestConfig
from data.dataset import Dataset
from data.errors import DataError
from data.maps import load_map
from data.mining import MiningConfig, mine_pairs
from data.plotting import plot_scene, save
from data.scene import build_scene
from data.synthetic import SyntheticConfig, generate
from data.tracks import load_tracks
from models.features import FeatureConfig


def _dist_to_polyline(p, pts):
    a, b = pts[:-1], pts[1:]
    ab = b - a
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab),
                                                              1e-12), 0, 1)
    return float(np.min(np.hypot(*(a + u[:, None] * ab - p).T)))


def _check_pair(table, pair, cfg=MiningConfig()):
    ego, opp = table.by_id(pair.ego_id, pair.case_id), table.by_id(pair.opponent_id,
                                                                   pair.case_id)
    ip = np.asarray(pair.interaction_point)
    for t in (ego, opp):
        assert _dist_to_polyline(ip, t.xy) <= 1.0
        assert t.observed(pair.frame - cfg.history_frames, pair.frame + cfg.horizon_frames)
    assert pair.ego_distance_m > 0 and pair.opponent_distance_m > 0
    assert min(pair.ego_time_s, pair.opponent_time_s) >= cfg.horizon_s - 1e-9
    assert abs(pair.ego_time_s - pair.opponent_time_s) <= cfg.max_arrival_gap_s + 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_synthetic_scene_has_the_circulating_vehicle_leading(seed):
    scene = generate(np.random.default_rng(seed))
    table = scene.tracks()
    pairs = mine_pairs(table, 0, scene.road_map)
    assert len(pairs) == 1
    (p,) = pairs
    assert (p.ego_id, p.opponent_id, p.leader, p.rule, p.kind) == (1, 2, "ego", "map", "merge")
    assert p.ego_time_s == pytest.approx(2.5)
    # The generator's gap is measured at the ring; the mined interaction point lies a little
    # before it on the angled entry, where the entering vehicle is slow: still behind.
    _, hi = SyntheticConfig().gap_s
    assert 0 < p.opponent_time_s - p.ego_time_s <= hi + 0.3
    _check_pair(table, p)


def test_without_a_map_the_free_drive_first_leads(synthetic_scene):
    (p,) = mine_pairs(synthetic_scene.tracks(), 0, None)
    assert p.rule == "free" and p.ego_id == 1


def test_ego_role_follower_swaps(synthetic_scene):
    (p,) = mine_pairs(synthetic_scene.tracks(), 0, synthetic_scene.road_map,
                      MiningConfig(ego="follower"))
    assert (p.ego_id, p.opponent_id, p.leader) == (2, 1, "opponent")


def test_config_validation():
    with pytest.raises(DataError):
        MiningConfig(horizon_s=0)
    with pytest.raises(DataError):
        MiningConfig(ego="both")


def test_scene_building(synthetic_scene, tmp_path):
    table = synthetic_scene.tracks()
    (p,) = mine_pairs(table, 0, synthetic_scene.road_map)
    scene = build_scene(table, p, synthetic_scene.road_map, "auto")
    assert scene.ego.path_source == "map" and scene.opponent.path_source == "map"
    for agent, dist in ((scene.ego, p.ego_distance_m), (scene.opponent, p.opponent_distance_m)):
        assert agent.s_ip - agent.s0 == pytest.approx(dist, abs=0.5)
        assert len(agent.history) == 11 and len(agent.future) > 25
        assert 0 < agent.v0 < 10
    rec = build_scene(table, p, None, "recorded")
    assert rec.ego.s_ip - rec.ego.s0 == pytest.approx(p.ego_distance_m, abs=0.05)
    with pytest.raises(DataError):
        build_scene(table, p, None, "map")
    with pytest.raises(DataError):
        build_scene(table, p, None, "gps")
    out = save(plot_scene(scene), tmp_path / "scene.png")
    assert out.stat().st_size > 10_000


def test_real_ft_file_000(interaction_root):
    ds = Dataset.open(interaction_root)
    table = load_tracks(ds.track_file("DR_USA_Roundabout_FT", 0))
    road_map = load_map(ds.map_path("DR_USA_Roundabout_FT"))
    pairs = mine_pairs(table, 0, road_map)
    assert len(pairs) >= 20
    for p in pairs:
        _check_pair(table, p)
        assert p.leader == "ego"
    assert pairs == mine_pairs(table, 0, road_map)  # deterministic
    keys = [(p.frame, p.ego_id, p.opponent_id) for p in pairs]
    assert keys == sorted(keys)
    assert sum(p.rule == "map" for p in pairs) >= len(pairs) // 3
    build_scene(table, pairs[0], road_map, "auto")


def test_real_other_roundabout(interaction_root):
    """Nothing scenario-specific: the EP roundabout mines with the same code."""
    ds = Dataset.open(interaction_root)
    table = load_tracks(ds.track_file("DR_USA_Roundabout_EP", 0))
    pairs = mine_pairs(table, 0, load_map(ds.map_path("DR_USA_Roundabout_EP")))
    assert len(pairs) >= 5
    for p in pairs:
        _check_pair(table, p)


def test_constant_velocity_gap_by_hand(synthetic_scene):
    from data.mining import constant_velocity_gap_s
    table = synthetic_scene.tracks()
    (p,) = mine_pairs(table, 0, synthetic_scene.road_map)
    v = {i: float(table.by_id(i).speed[table.by_id(i).index(p.frame)]) for i in (1, 2)}
    want = p.opponent_distance_m / v[2] - p.ego_distance_m / v[1]
    assert constant_velocity_gap_s(p, table) == pytest.approx(want)
    # a standing vehicle counts as moving at min_speed_mps, not as never arriving
    slow = constant_velocity_gap_s(p, table, min_speed_mps=100.0)
    assert slow == pytest.approx((p.opponent_distance_m - p.ego_distance_m) / 100.0)


def test_free_drive_time_by_hand():
    from data.rules import free_drive_time_s
    assert free_drive_time_s(10.0, 0.0, 1.0, 100.0) == pytest.approx(np.sqrt(20.0))
    # capped: 2 s to reach 2 m/s (2 m), then 8 m at 2 m/s
    assert free_drive_time_s(10.0, 0.0, 1.0, 2.0) == pytest.approx(6.0)
    assert free_drive_time_s(0.0, 3.0, 1.0, 10.0) == 0.0


def test_contested_start_meets_its_rule_and_agrees_with_mining(synthetic_scene):
    from data.contest import ContestConfig, contested_start, free_drive_gap_s
    from data.mining import pair_for
    from data.scene import speed_limit_mps
    table, road_map = synthetic_scene.tracks(), synthetic_scene.road_map
    (p,) = mine_pairs(table, 0, road_map)
    vmax = speed_limit_mps(road_map)
    assert free_drive_gap_s(p, table, vmax) > 0.1  # the mined frame is not contested enough
    cfg = ContestConfig(max_gap_s=0.1)
    q = contested_start(p, table, vmax, cfg)
    assert p.frame - 30 <= q.frame < p.frame
    assert abs(free_drive_gap_s(q, table, vmax)) <= 0.1
    for tid in (q.ego_id, q.opponent_id):
        assert table.by_id(tid).speed[table.by_id(tid).index(q.frame)] >= cfg.min_speed_mps
    # the latest such frame: one frame later the rule fails
    later = pair_for(table, p.ego_id, p.opponent_id, q.frame + 1, 0, road_map)
    assert abs(free_drive_gap_s(later, table, vmax)) > 0.1
    same = pair_for(table, p.ego_id, p.opponent_id, q.frame, 0, road_map)
    assert q.ego_distance_m == pytest.approx(same.ego_distance_m, abs=1e-6)
    assert q.opponent_distance_m == pytest.approx(same.opponent_distance_m, abs=1e-6)
    assert q.ego_time_s == pytest.approx(same.ego_time_s)
    assert contested_start(p, table, vmax, ContestConfig(min_time_s=100.0)) is None
    with pytest.raises(DataError):
        ContestConfig(max_gap_s=0.0)


@pytest.mark.parametrize("build, error, field", [
    (lambda: MiningConfig(history_s=float("nan")), DataError, "MiningConfig.history_s"),
    (lambda: MiningConfig(min_approach_m=0.0), DataError, "MiningConfig.min_approach_m"),
    (lambda: ContestConfig(accel_mps2=-1.0), DataError, "ContestConfig.accel_mps2"),
    (lambda: SyntheticConfig(ring_radius_m=float("inf")), ValueError,
     "SyntheticConfig.ring_radius_m"),
    (lambda: FeatureConfig(lanes=True), ValueError, "FeatureConfig.lanes"),
])
def test_configs_name_the_field_that_is_not_positive(build, error, field):
    with pytest.raises(error, match=f"{field} must be positive"):
        build()
