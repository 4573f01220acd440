"""Right of way from what is known at the start frame (issues 28 and 31): the rules by
hand, no hindsight, and the junctions' pairs."""

import dataclasses
import json

import numpy as np
import pytest

from data import rules
from data.maps import AllWayStop, Lane, RoadMap
from data.mining import MiningConfig, _leader_first, mine_pairs, prepare_agents
from data.refpath import path_from_positions


def test_stop_arrival_past_is_recorded_future_is_free_drive():
    frames = np.arange(100, 140)
    s = np.linspace(0.0, 39.0, 40)  # 1 m a frame: 10 m/s
    # reach = 20 - 2 - 1 = 17 m, recorded at frame 117: before the start (130), known
    assert rules.stop_arrival_s(s, frames, 20.0, 130, 4.0, 10.0, 15.0, 0.1) == \
        pytest.approx(-1.3)
    # from frame 105 (s = 5 m, 10 m/s) the line is 12 m ahead: free drive from the start
    t = rules.stop_arrival_s(s, frames, 20.0, 105, 4.0, 10.0, 15.0, 0.1)
    assert t == pytest.approx(rules.free_drive_time_s(12.0, 10.0, rules.FREE_ACCEL_MPS2, 15.0))


def test_stop_and_go_by_hand():
    go = rules.free_drive_time_s
    # at rest on the point: the rest of the way from rest
    assert rules.stop_and_go_time_s(0.0, 10.0, 5.0, 1.0, 10.0) == pytest.approx(go(10, 0, 1, 10))
    # from rest 10 m short: up to sqrt(10) m/s and down again, 2 sqrt(10) s
    assert rules.stop_and_go_time_s(10.0, 30.0, 0.0, 1.0, 10.0) == \
        pytest.approx(2 * 10 ** 0.5 + go(20, 0, 1, 10))
    # too fast to stop at 1 m/s^2: brakes at once, uniformly
    assert rules.stop_and_go_time_s(5.0, 10.0, 6.0, 1.0, 10.0) == \
        pytest.approx(2 * 5 / 6 + go(5, 0, 1, 10))
    # far: up to the limit (5 s, 37.5 m), cruise 112.5 m, brake (10 s, 50 m)
    assert rules.stop_and_go_time_s(200.0, 210.0, 5.0, 1.0, 10.0) == \
        pytest.approx(5 + 11.25 + 10 + go(10, 0, 1, 10))


def _straight_map():
    lane = Lane(7, np.array([[0.0, 2], [30, 2]]), np.array([[0.0, -2], [30, -2]]),
                np.array([[0.0, 0], [30, 0]]), "line_thin", "line_thin")
    return RoadMap((lane,), stops=(AllWayStop((7,), (np.array([[12.0, -2], [12, 2]]),)),))


def test_stop_line_on_the_path():
    path = path_from_positions(np.stack([np.linspace(0, 30, 61), np.zeros(61)], 1))
    m = _straight_map()
    assert rules.stop_line_s(path, 20.0, np.array([7, 7]), m, 15.0) == \
        pytest.approx(12.0, abs=0.3)
    assert rules.stop_line_s(path, 20.0, np.array([8]), m, 15.0) is None  # not its lanelet
    assert rules.stop_line_s(path, 10.0, np.array([7]), m, 5.0) is None  # line beyond the IP


@pytest.fixture(scope="module")
def ma(interaction_root):
    from phmcts.wiring.sources import load_file
    return load_file(str(interaction_root), "DR_USA_Intersection_MA", 0)


def test_the_leader_never_reads_the_recorded_future(ma):
    """Rewriting both vehicles' recorded progress after the start frame (the follower
    racing ahead, the leader standing) changes no leader."""
    cfg = MiningConfig()
    agents = prepare_agents(ma.tracks, cfg)
    pairs = mine_pairs(ma.tracks, 0, ma.road_map, cfg, agents)
    checked = 0
    for p in pairs[:40]:
        ego, opp = (agents[(p.case_id, t)] for t in (p.ego_id, p.opponent_id))
        s_e = ego.s[ego.track.index(p.frame)] + p.ego_distance_m
        s_o = opp.s[opp.track.index(p.frame)] + p.opponent_distance_m

        def rewrite(a, speed):
            i = a.track.index(p.frame)
            s = a.s.copy()
            s[i + 1:] = s[i] + speed * 0.1 * np.arange(1, len(s) - i)
            return dataclasses.replace(a, s=s)
        leads, rule = _leader_first(rewrite(ego, 0.0), rewrite(opp, 30.0), s_e, s_o,
                                    p.frame, ma.road_map, cfg, p.kind)
        assert (leads, rule) == (True, p.rule), p
        checked += 1
    assert checked == min(40, len(pairs))


def test_scenes_on_the_junctions_name_a_start_frame_rule(interaction_root, capsys):
    from phmcts.commands.cli import main
    for scen in ("DR_USA_Intersection_MA", "DR_USA_Intersection_EP0"):
        assert main(["scenes", "--data-root", str(interaction_root), "--scenario", scen,
                     "--files", "0", "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        assert doc["pairs"] and {p["rule"] for p in doc["pairs"]} <= set(rules.RULES)
        assert set(doc["rules"]) <= set(rules.RULES)
        assert sum(v["pairs"] for v in doc["rules"].values()) == len(doc["pairs"])
        stop = doc["rules"].get("stop")
        assert stop is not None and stop["pairs"] > 0  # both junctions are all-way stops
        for p in doc["pairs"]:
            assert p["recorded_first"] in ("ego", "opponent")


def test_contested_starts_heed_the_owed_stops(ma):
    """A contested start at the all-way stop is contested with each owed stop made: the
    gap that forgets the stops is another, and the owed stop is read at the start frame."""
    from data.contest import ContestConfig, contested_start, free_drive_gap_s
    from data.scene import build_scene, speed_limit_mps
    cfg, vmax = MiningConfig(), speed_limit_mps(ma.road_map)
    agents = prepare_agents(ma.tracks, cfg)
    found = owing = differ = 0
    for p in mine_pairs(ma.tracks, 0, ma.road_map, cfg, agents):
        q = contested_start(p, ma.tracks, vmax, prepared=agents, road_map=ma.road_map)
        if q is None:
            continue
        found += 1
        gap = free_drive_gap_s(q, ma.tracks, vmax, road_map=ma.road_map)
        assert abs(gap) <= ContestConfig.max_gap_s + 1e-9
        scene = build_scene(ma.tracks, q, ma.road_map)
        if scene.ego.stop_s is not None or scene.opponent.stop_s is not None:
            owing += 1
            differ += abs(free_drive_gap_s(q, ma.tracks, vmax) - gap) > 0.5
    assert found >= 10 and owing >= 1 and differ >= 1
