"""Shared-lane conflicts (data.lanes): diverging and following pairs, led by the one ahead."""

import numpy as np
import pandas as pd
import pytest

from data.dataset import Dataset
from data.errors import DataError
from data.maps import load_map
from data.mining import ORDER_OPEN, MiningConfig, mine_pairs
from data.refpath import path_from_positions
from data.tracks import FRAME_DT, load_tracks, table_from_frame

SPEED = 8.0


def _route(turn: bool, reverse: bool = False) -> np.ndarray:
    """``[n, 2]``: 60 m east, then on east (``turn=False``) or a 20 m-radius left turn."""
    x = np.arange(0.0, 60.0, 0.25)
    pts = [np.stack([x, np.zeros_like(x)], 1)]
    if turn:
        a = np.linspace(0, np.pi / 2, 120)[1:]
        pts.append(np.stack([60 + 20 * np.sin(a), 20 - 20 * np.cos(a)], 1))
    else:
        x2 = np.arange(60.0, 100.0, 0.25)
        pts.append(np.stack([x2, np.zeros_like(x2)], 1))
    xy = np.concatenate(pts)
    return xy[::-1] if reverse else xy


def _rows(track_id: int, first: int, xy: np.ndarray, lateral: float) -> pd.DataFrame:
    path = path_from_positions(xy)
    s = np.arange(0.0, path.length, SPEED * FRAME_DT)
    pos, psi = path.xy(s), path.heading(s)
    pos = pos + lateral * np.stack([-np.sin(psi), np.cos(psi)], 1)
    frames = first + np.arange(len(s))
    return pd.DataFrame({"track_id": track_id, "frame_id": frames, "timestamp_ms": frames * 100,
                         "agent_type": "car", "x": pos[:, 0] + 1000, "y": pos[:, 1] + 1000,
                         "vx": SPEED * np.cos(psi), "vy": SPEED * np.sin(psi), "psi_rad": psi,
                         "length": 4.5, "width": 1.8})


def _table(turn_b: bool, delay_frames: int = 15, reverse_b: bool = False):
    """Vehicle 1 ahead going straight, vehicle 2 ``delay_frames`` behind it in the same
    lane (0.3 m to one side), turning left (``turn_b``) or straight on."""
    return table_from_frame(pd.concat([
        _rows(1, 1, _route(False), 0.0),
        _rows(2, 1 + delay_frames, _route(turn_b, reverse_b), 0.3)], ignore_index=True))


def test_a_lane_that_splits_is_a_diverging_pair_led_by_the_one_ahead():
    (p,) = mine_pairs(_table(turn_b=True), 0, None)
    assert (p.kind, p.rule, p.ego_id, p.leader) == ("diverge", "lane", 1, "ego")
    assert p.recorded_first == "ego"
    assert 55 < p.interaction_point[0] - 1000 < 66  # where the turn leaves the lane
    assert p.ego_distance_m < p.opponent_distance_m
    gap = p.opponent_time_s - p.ego_time_s
    assert gap == pytest.approx(15 * FRAME_DT, abs=0.2)


def test_a_lane_shared_to_the_end_is_a_following_pair():
    (p,) = mine_pairs(_table(turn_b=False), 0, None)
    assert (p.kind, p.rule, p.ego_id) == ("follow", "lane", 1)
    assert p.interaction_point[0] - 1000 < 100 - MiningConfig().ip_search_m + 0.5


def test_no_shared_lane_the_other_way_or_too_far_apart_in_time():
    assert mine_pairs(_table(turn_b=False, reverse_b=True), 0, None) == []
    assert mine_pairs(_table(turn_b=True, delay_frames=45), 0, None) == []  # 4.5 s behind


def test_the_order_open_kinds_leave_the_lane_out():
    assert mine_pairs(_table(turn_b=True), 0, None, MiningConfig(kinds=ORDER_OPEN)) == []
    with pytest.raises(DataError):
        MiningConfig(kinds=("overtake",))
    with pytest.raises(DataError):
        MiningConfig(kinds=())


def test_real_junction_lanes(interaction_root):
    """MA file 000: the shared-lane pairs are led by the one ahead, and the recording never
    has the one behind pass first; the crossing and merging pairs are the order-open
    miner's, unchanged."""
    ds = Dataset.open(interaction_root)
    table = load_tracks(ds.track_file("DR_USA_Intersection_MA", 0))
    road_map = load_map(ds.map_path("DR_USA_Intersection_MA"))
    pairs = mine_pairs(table, 0, road_map)
    lane = [p for p in pairs if p.rule == "lane"]
    assert lane and {p.kind for p in lane} <= {"diverge", "follow"}
    assert all(p.recorded_first == p.leader for p in lane)
    open_ = mine_pairs(table, 0, road_map, MiningConfig(kinds=ORDER_OPEN))
    assert open_ == [p for p in pairs if p.kind in ORDER_OPEN]


def test_kinds_lists_are_checked():
    from phmcts.wiring.sources import mining_of
    assert mining_of("diverge, follow").kinds == ("diverge", "follow")
    for bad in ("", "cross,overtake", ","):
        with pytest.raises(DataError, match="--kinds"):
            mining_of(bad)


def test_bad_kinds_at_the_cli_are_one_line_and_exit_2(interaction_root, capsys):
    from phmcts.commands.cli import main
    for argv in (["scenes", "--data-root", str(interaction_root), "--scenario",
                  "DR_USA_Intersection_MA", "--files", "0", "--kinds", "cross,u-turn"],
                 ["evaluate-joint", "--data-root", str(interaction_root), "--scenario",
                  "DR_USA_Intersection_MA", "--kinds", ""]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--kinds" in err[0]
