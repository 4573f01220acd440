import pytest

from data.dataset import Dataset, format_file_list, parse_file_list, parse_validation_list
from data.errors import DataError


def test_validation_list(tmp_path):
    p = tmp_path / "val.txt"
    p.write_text("A_Scene \nvehicle_tracks_003\nvehicle_tracks_010\n\nB_Other\nvehicle_tracks_000\n")
    assert parse_validation_list(p) == {"A_Scene": {3, 10}, "B_Other": {0}}
    p.write_text("vehicle_tracks_003\n")
    with pytest.raises(DataError, match="before any scenario"):
        parse_validation_list(p)


def test_layout_and_split(tmp_path, synthetic_scene):
    synthetic_scene.write(tmp_path)
    d = tmp_path / "recorded_trackfiles" / "SYN_Roundabout"
    (d / "vehicle_tracks_001.csv").write_bytes((d / "vehicle_tracks_000.csv").read_bytes())
    (tmp_path / "recorded_trackfiles" / "validation-set-list_INTERACTION-dataset_v1.txt"
     ).write_text("SYN_Roundabout\nvehicle_tracks_001\n")
    ds = Dataset.open(tmp_path)
    assert ds.scenarios() == ["SYN_Roundabout"]
    assert list(ds.track_files("SYN_Roundabout")) == [0, 1]
    assert ds.split_files("SYN_Roundabout", "val") == [1]
    assert ds.split_files("SYN_Roundabout", "train") == [0]
    assert ds.split_files("SYN_Roundabout", "all") == [0, 1]
    assert ds.map_path("SYN_Roundabout").name == "SYN_Roundabout.osm"
    with pytest.raises(DataError, match="unknown split"):
        ds.split_files("SYN_Roundabout", "test")
    with pytest.raises(DataError, match="unknown scenario 'Nope'.*SYN_Roundabout"):
        ds.track_files("Nope")
    with pytest.raises(DataError, match="no vehicle_tracks_007.csv.*000-001"):
        ds.track_file("SYN_Roundabout", 7)


def test_bad_roots(tmp_path):
    with pytest.raises(DataError, match="not a folder"):
        Dataset.open(tmp_path / "missing")
    with pytest.raises(DataError, match="release layout"):
        Dataset.open(tmp_path)


def test_file_lists():
    assert parse_file_list("0,3,5-7,3") == [0, 3, 5, 6, 7]
    assert format_file_list([0, 1, 2, 5, 7, 8]) == "000-002, 005, 007-008"
    for bad in ("a", "1,,2", "5-2", "-1"):
        with pytest.raises(DataError):
            parse_file_list(bad)


def test_real_split(interaction_root):
    ds = Dataset.open(interaction_root)
    for scenario in ds.scenarios():
        files = ds.split_files(scenario, "all")
        val = ds.split_files(scenario, "val")
        assert val and set(val) < set(files)
        assert set(ds.split_files(scenario, "train")) == set(files) - set(val)
        assert ds.map_path(scenario) is not None
    scenario = ds.scenarios()[0]
    assert ds.chosen_files(scenario, "1,0-1") == [0, 1]
    with pytest.raises(DataError, match="vehicle_tracks_999"):
        ds.chosen_files(scenario, "0,999")
    assert ds.files_of_one([scenario], "0") == [0]
    with pytest.raises(DataError, match="exactly one --scenario"):
        ds.files_of_one(ds.scenarios()[:2], "0")
