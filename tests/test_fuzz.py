"""Property-based fuzzing of what users hand the project: track CSVs, Lanelet2 maps,
checkpoints and experiment results for ``merge``. Whatever the input, the loader either
succeeds or raises :class:`~data.errors.DataError` (the CLI: exit 0 or 2, never 1).
The budget is fixed (``derandomize``: the same examples in every CI run)."""

import io
import json
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from data.errors import DataError
from data.tracks import COLUMNS, load_tracks

BUDGET = settings(max_examples=60, deadline=None, derandomize=True,
                  suppress_health_check=[HealthCheck.too_slow])

NUMBERS = st.one_of(
    st.integers(-5, 5).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["1e308", "-1e308", "1e23", "nan", "", " ", "inf", "0x1F", "1,5",
                     "car", "3.5e", "-0", "9007199254740993"]))
CELL = st.one_of(NUMBERS, st.text(max_size=6))


@st.composite
def track_csv(draw) -> bytes:
    """A mostly well-formed track file with a few cells, the header or bytes broken."""
    header = list(COLUMNS)
    if draw(st.booleans()):
        header = draw(st.permutations(header))[:draw(st.integers(1, len(header)))]
    rows = []
    for k in range(draw(st.integers(0, 12))):
        track = draw(st.integers(1, 3))
        good = {"track_id": str(track), "frame_id": str(k + 1), "timestamp_ms": str(100 * k),
                "agent_type": "car", "x": f"{1000 + k:.3f}", "y": "900.0", "vx": "5.0",
                "vy": "0.0", "psi_rad": "0.1", "length": "4.5", "width": "1.8"}
        rows.append([draw(CELL) if draw(st.integers(0, 9)) == 0 else good[c] for c in header])
    text = "\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n"
    data = text.encode("utf-8", "surrogatepass")
    if draw(st.booleans()):
        at = draw(st.integers(0, len(data)))
        data = data[:at] + draw(st.binary(max_size=4)) + data[at:]
    return data


def _loaded(data: bytes, name: str, loader):
    """``loader(path)`` of ``data`` written to a file ``name``; ``None`` on a DataError
    (any other exception fails the test)."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / name
        path.write_bytes(data)
        try:
            return loader(path)
        except DataError:
            return None


@BUDGET
@given(track_csv())
def test_track_loader_never_crashes(data):
    table = _loaded(data, "vehicle_tracks_000.csv", load_tracks)
    assert table is None or table.n_rows > 0


def _map_text() -> str:
    import numpy as np

    from data.maps import write_osm
    from data.synthetic import generate
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.osm"
        write_osm(generate(np.random.default_rng(0)).road_map, path)
        return path.read_text()


MAP = _map_text()


@st.composite
def broken_map(draw) -> bytes:
    lines = MAP.splitlines()
    for _ in range(draw(st.integers(0, 6))):
        k = draw(st.integers(0, len(lines) - 1))
        kind = draw(st.sampled_from(["drop", "number", "text"]))
        if kind == "drop":
            del lines[k]
        elif kind == "number":
            lines[k] = lines[k].replace('lat="', f'lat="{draw(NUMBERS)}', 1)
        else:
            lines[k] = draw(st.text(max_size=20))
    data = "\n".join(lines).encode("utf-8", "surrogatepass")
    if draw(st.booleans()):
        data = data[:draw(st.integers(0, len(data)))]
    return data


@BUDGET
@given(broken_map())
def test_map_loader_never_crashes(data):
    from data.maps import load_map
    road_map = _loaded(data, "m.osm", load_map)
    assert road_map is None or road_map.lanes


PLAIN = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(), st.text(max_size=5),
                               st.floats(allow_nan=False)),
                     lambda inner: st.one_of(st.lists(inner, max_size=3),
                                             st.dictionaries(st.text(max_size=6), inner,
                                                             max_size=3)), max_leaves=8)


@st.composite
def checkpoint_doc(draw):
    import torch
    doc = draw(st.dictionaries(st.sampled_from(["format", "version", "config", "members",
                                                "meta", "resume", "x"]), PLAIN, max_size=6))
    if draw(st.booleans()):
        doc["format"], doc["version"] = "phmcts-ensemble", 1
    if draw(st.booleans()):
        doc["members"] = [{draw(st.text(max_size=5)): torch.zeros(draw(st.integers(0, 3)))}]
    return doc


@BUDGET
@given(checkpoint_doc(), st.booleans())
def test_checkpoint_loader_never_crashes(doc, raw):
    import torch

    from models.checkpoint import load_members
    if raw:
        data = json.dumps(doc, default=str).encode()
    else:
        buf = io.BytesIO()
        torch.save(doc, buf)
        data = buf.getvalue()
    loaded = _loaded(data, "c.pt", load_members)
    assert loaded is None or len(loaded[1]) >= 1


RESULTS = st.one_of(PLAIN, st.fixed_dictionaries(
    {"experiment": st.sampled_from(["search", "closed-loop", "nope"]),
     "settings": st.one_of(st.just({}), PLAIN),
     "records": st.lists(st.one_of(PLAIN, st.fixed_dictionaries(
         {"job_index": st.one_of(st.integers(-2, 3), PLAIN)}, optional={"x": PLAIN})),
         max_size=3)}))


@BUDGET
@given(st.lists(RESULTS, min_size=1, max_size=2), st.booleans())
def test_merge_never_crashes(docs, run_json):
    from phmcts.commands.cli import main
    with tempfile.TemporaryDirectory() as d:
        dirs = []
        for k, doc in enumerate(docs):
            p = Path(d) / f"s{k}"
            p.mkdir()
            (p / "results.json").write_text(json.dumps(doc))
            if run_json:
                (p / "run.json").write_text(json.dumps(doc))
            dirs.append(str(p))
        assert main(["experiment", "merge", *dirs, "--out", str(Path(d) / "m")]) in (0, 2)
