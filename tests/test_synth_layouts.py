"""The synthetic family (issue 44, item 5): roundabouts of other radii, arm counts and
angles and junctions of other crossing angles, each a scenario the loaders, the miner
and the law's commands read like the dataset's."""

import json

import numpy as np
import pytest

from data.dataset import Dataset
from data.synth_junction import JunctionConfig
from data.synth_layouts import HELD_OUT, LAYOUTS, TRAINING, scene, write_layouts
from data.synthetic import SyntheticConfig, build_map, generate, route


def test_the_default_roundabout_is_the_four_arm_member_of_the_family():
    """Arms evenly spaced by default: the same lanelets, ids and routes as before."""
    m = build_map(SyntheticConfig())
    assert [la.id for la in m.lanes] == list(range(1, 17))
    assert [r.yielding for r in m.rules] == [(9,), (10,), (11,), (12,)]
    three = build_map(SyntheticConfig(arms=3, ring_radius_m=14.0, junction_deg=30.0))
    assert len(three.lanes) == 12 and three.rules[0].yielding == (7,)
    p = route(three, 2, 1)  # the circulating car: arm 2 past arm 0 to arm 1
    end = p.xy(np.array([p.length]))[0]
    assert np.degrees(np.arctan2(end[1] - 1000, end[0] - 1000)) == pytest.approx(120, abs=2)


@pytest.mark.parametrize("bad", [dict(arms=2), dict(arms=4, arm_angles_deg=(0, 90, 180)),
                                 dict(arm_angles_deg=(10, 100, 190, 280)),
                                 dict(arm_angles_deg=(0, 40, 180, 270))])
def test_bad_roundabouts_are_refused(bad):
    with pytest.raises(ValueError):
        SyntheticConfig(**bad)


@pytest.mark.parametrize("bad", [dict(crossing_deg=20), dict(movement="left"),
                                 dict(gap_s=(2.0, 1.0))])
def test_bad_junctions_are_refused(bad):
    with pytest.raises(ValueError):
        JunctionConfig(**bad)


def test_a_layouts_files_are_the_same_wherever_written(tmp_path):
    a = scene("SYN_Junction_X60", 5).frame
    b = scene("SYN_Junction_X60", 5).frame
    assert a.equals(b) and not a.equals(scene("SYN_Junction_X60", 6).frame)
    assert set(HELD_OUT) & set(TRAINING) == set() and set(HELD_OUT) | set(TRAINING) == set(LAYOUTS)
    # the default scene's generator is untouched by the family: seed 0 as ever
    assert generate(np.random.default_rng(0)).frame.equals(
        generate(np.random.default_rng(0), SyntheticConfig()).frame)


def test_every_layout_is_a_scenario_with_contested_starts_and_a_split(tmp_path):
    import argparse

    from phmcts.wiring.loops import contested_pairs
    write_layouts(tmp_path, list(LAYOUTS), 8)
    ds = Dataset.open(tmp_path)
    kinds = {}
    for name in LAYOUTS:
        assert ds.split_files(name, "val") == [3, 7] and len(ds.split_files(name, "train")) == 6
        ns = argparse.Namespace(data_root=str(tmp_path), scenario=name, split="train",
                                pairs=4, max_gap=1.0)
        pairs = contested_pairs(ns)
        assert {p["rule"] for p in pairs} == {"map"}  # the map's right of way decides
        assert all(p["ego_id"] == 1 for p in pairs)  # the priority car leads
        kinds[name] = {p["kind"] for p in pairs}
    assert kinds["SYN_Junction_X60"] == {"cross"} and kinds["SYN_Junction_M90"] == {"merge"}
    assert kinds["SYN_Roundabout_R30_A5"] == {"merge"}
    write_layouts(tmp_path, ["SYN_Junction_X90"], 12)  # more files: the list merged
    assert Dataset.open(tmp_path).split_files("SYN_Junction_X90", "val") == [3, 7, 11]
    assert Dataset.open(tmp_path).split_files("SYN_Junction_X60", "val") == [3, 7]


def test_synth_writes_layouts_lists_them_and_refuses_a_bad_name(tmp_path, capsys):
    from phmcts.commands.cli import main
    assert main(["synth", "--list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["layout"] for r in rows] == list(LAYOUTS)
    assert sum(r["held_out"] for r in rows) == len(HELD_OUT)
    out = tmp_path / "syn"
    assert main(["synth", "--layout", "SYN_Junction_X60,nope", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0] and not out.exists()
    assert main(["synth", "--layout", "synthetic", "--files", "4", "--out", str(out),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenarios"] == list(TRAINING) and len(doc["files"]) == 4 * len(TRAINING)
    assert Dataset.open(out).scenarios() == sorted(TRAINING)
