import numpy as np
import pandas as pd
import pytest

from data.errors import TrackFormatError
from data.tracks import COLUMNS, load_tracks, table_from_frame


def _frame(n_tracks=2, n=5):
    rows = []
    for tid in range(1, n_tracks + 1):
        for f in range(1, n + 1):
            rows.append(dict(track_id=tid, frame_id=f, timestamp_ms=100 * f, agent_type="car",
                             x=1000.0 + f, y=1000.0 + tid, vx=10.0, vy=0.0, psi_rad=0.0,
                             length=4.5, width=1.8))
    return pd.DataFrame(rows)[list(COLUMNS)]


def _write(tmp_path, df, name="vehicle_tracks_000.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


def test_loads_v10_file(tmp_path):
    table = load_tracks(_write(tmp_path, _frame()))
    assert len(table) == 2 and table.n_rows == 10
    t = table.by_id(2)
    assert t.frames.tolist() == [1, 2, 3, 4, 5]
    np.testing.assert_allclose(t.xy[:, 1], 1002.0)
    assert t.length == 4.5 and t.case_id is None
    assert t.observed(1, 5) and not t.observed(0, 5)
    assert t.index(3) == 2
    with pytest.raises(KeyError):
        t.index(9)


def test_loads_v12_cases_with_repeated_track_ids(tmp_path):
    a, b = _frame(1), _frame(1)
    a.insert(0, "case_id", 1)
    b.insert(0, "case_id", 2)
    b["x"] += 50
    table = load_tracks(_write(tmp_path, pd.concat([b, a]), "DR_X_train.csv"))
    assert len(table) == 2
    assert table.by_id(1, case_id=2).xy[0, 0] == pytest.approx(1051.0)
    assert [t.case_id for t in table.tracks()] == [1, 2]


def test_v12_test_flags_and_pedestrians(tmp_path):
    df = _frame(1)
    df.insert(0, "case_id", 1)
    df["track_to_predict"] = 1
    df["interesting_agent"] = 0
    ped = df.iloc[:2].copy()
    ped["agent_type"] = "pedestrian/bicycle"
    ped["track_id"] = 9
    ped[["psi_rad", "length", "width"]] = np.nan
    table = load_tracks(_write(tmp_path, pd.concat([df, ped]), "DR_X_test.csv"))
    assert len(table) == 1


def test_rows_out_of_file_order_are_sorted(tmp_path):
    df = _frame().iloc[::-1]
    df = pd.concat([df[df.track_id == 2].iloc[::-1], df[df.track_id == 1].iloc[::-1]])
    table = load_tracks(_write(tmp_path, df))
    assert [t.track_id for t in table.tracks()] == [1, 2]


def _bad(tmp_path, mutate):
    df = _frame()
    df = mutate(df)
    p = tmp_path / "bad.csv"
    if isinstance(df, str):
        p.write_text(df)
    else:
        df.to_csv(p, index=False)
    with pytest.raises(TrackFormatError) as e:
        load_tracks(p)
    return e.value


def test_missing_column(tmp_path):
    e = _bad(tmp_path, lambda d: d.drop(columns=["vy"]))
    assert "missing column(s) vy" in str(e) and e.line == 1 and "bad.csv" in str(e)


def test_extra_column(tmp_path):
    e = _bad(tmp_path, lambda d: d.assign(extra=1))
    assert "unexpected column(s) extra" in str(e)


def test_non_numeric_value(tmp_path):
    def mutate(d):
        d = d.astype(object)
        d.loc[3, "x"] = "abc"
        return d
    e = _bad(tmp_path, mutate)
    assert e.line == 5 and e.column == "x" and "'abc'" in str(e)


def test_nan_value(tmp_path):
    def mutate(d):
        d.loc[6, "psi_rad"] = np.nan
        return d
    e = _bad(tmp_path, mutate)
    assert e.line == 8 and e.column == "psi_rad"


def test_non_integer_frame(tmp_path):
    def mutate(d):
        d["frame_id"] = d["frame_id"].astype(float)
        d.loc[2, "frame_id"] = 2.5
        return d
    e = _bad(tmp_path, mutate)
    assert e.column == "frame_id" and "integer" in str(e)


def test_duplicate_track_frame(tmp_path):
    e = _bad(tmp_path, lambda d: pd.concat([d.iloc[:3], d.iloc[2:3], d.iloc[3:]],
                                           ignore_index=True))
    assert "duplicate frame 3 of track 1" in str(e) and e.line == 5


def test_gap_in_track(tmp_path):
    e = _bad(tmp_path, lambda d: d.drop(index=2).reset_index(drop=True))
    assert "gap in track 1" in str(e) and e.line == 4


def test_non_monotonic_frames(tmp_path):
    e = _bad(tmp_path, lambda d: d.iloc[[0, 2, 1, 3, 4, 5, 6, 7, 8, 9]])
    assert "not increasing" in str(e) and e.line == 4


@pytest.mark.parametrize("col", ["length", "width"])
def test_negative_size(tmp_path, col):
    def mutate(d):
        d.loc[7, col] = -1.0
        return d
    e = _bad(tmp_path, mutate)
    assert e.column == col and e.line == 9 and "positive" in str(e)


def test_empty_and_header_only_and_missing(tmp_path):
    assert "empty file" in str(_bad(tmp_path, lambda d: ""))
    assert "no data rows" in str(_bad(tmp_path, lambda d: ",".join(COLUMNS) + "\n"))
    with pytest.raises(TrackFormatError, match="file not found"):
        load_tracks(tmp_path / "nope.csv")


def test_ragged_row(tmp_path):
    text = ",".join(COLUMNS) + "\n1,1,100,car,1,2,3,4,0,4.5,1.8\n1,2,200,car,1,2,3\n"
    e = _bad(tmp_path, lambda d: text)
    assert "bad.csv" in str(e)


def test_table_from_frame_validates_like_a_file():
    df = _frame()
    df.loc[4, "width"] = 0.0
    with pytest.raises(TrackFormatError, match="width"):
        table_from_frame(df)


def test_real_file_loads(interaction_root):
    p = interaction_root / "recorded_trackfiles" / "DR_USA_Roundabout_FT" / "vehicle_tracks_000.csv"
    table = load_tracks(p)
    assert len(table) > 100
    for t in table.tracks()[:20]:
        assert np.all(np.diff(t.frames) == 1)
        assert t.length > 0 and t.width > 0


@pytest.mark.parametrize("chunk", [7, 1 << 22])
def test_a_line_too_long_is_refused_before_it_is_read(synthetic_root, tmp_path, chunk):
    """(issue 45) a valid header and a 1e9-byte line exhausted memory in the parser; the
    line is found in a streaming pass, its number named (chunks smaller than a line
    too)."""
    from data.errors import TrackFormatError
    from data.tracks import MAX_LINE_BYTES, _check_line_lengths
    src = next((synthetic_root / "recorded_trackfiles").rglob("*.csv"))
    lines = src.read_bytes().split(b"\n")
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"\n".join(lines[:2] + [b"\0" * (MAX_LINE_BYTES + 1)] + lines[2:]))
    with pytest.raises(TrackFormatError, match="line 3: a line longer than"):
        _check_line_lengths(bad, chunk)
    _check_line_lengths(src, chunk)  # a real file passes


def test_an_empty_agent_type_and_a_stopped_clock_are_refused(tmp_path):
    """(issue 45) both were accepted silently: an empty agent_type read as a vehicle, and
    all-zero timestamps beside frames that advance."""
    df = _frame()
    df.loc[3, "agent_type"] = ""
    with pytest.raises(TrackFormatError, match="line 5, column 'agent_type': empty"):
        load_tracks(_write(tmp_path, df))
    df = _frame()
    df["timestamp_ms"] = 0
    with pytest.raises(TrackFormatError, match="line 3, column 'timestamp_ms': timestamp_ms"):
        load_tracks(_write(tmp_path, df))
    df = _frame()
    df["timestamp_ms"] += 500  # another origin of the same clock is fine
    assert load_tracks(_write(tmp_path, df)).n_rows == 10
