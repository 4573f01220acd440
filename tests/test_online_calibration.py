"""The online calibrator (issue 29): the update as the papers state it, known answers,
the long-run guarantee, the bounds, and the stream's timing (no score before its truth)."""

import json

import numpy as np
import pytest

from models.online_calibration import QuantileTracker, TrackerConfig, chi2_2
from training import stream as S


def test_tracker_is_the_quantile_tracking_rule():
    """q_{t+1} = q_t + eta (1[s_t > q_t] - alpha) on the log score, written out by hand."""
    rng = np.random.default_rng(0)
    cfg = TrackerConfig(rate=0.05)
    tr = QuantileTracker(1, cfg)
    q = {lv: np.log(-2 * np.log(1 - lv)) for lv in cfg.levels}
    for s in rng.exponential(3.0, 500):
        tr.update(np.array([s]))
        for k, lv in enumerate(cfg.levels):
            q[lv] += 0.05 * (float(np.log(s) > q[lv]) - (1 - lv))
            assert tr.q[k, 0] == pytest.approx(q[lv], abs=1e-12)


def test_tracker_finds_a_known_quantile():
    """Scores c * chi2(2): the 90% threshold goes to c * 4.605 and the misses to 10%."""
    rng = np.random.default_rng(1)
    c = 2.5
    tr = QuantileTracker(2)
    misses = []
    for s in c * rng.chisquare(2, (30000, 2)):
        misses.append(s > tr.thresholds()[1])
        tr.update(s)
    assert tr.thresholds()[1] == pytest.approx(c * chi2_2(0.9), rel=0.12)
    assert np.mean(misses[10000:]) == pytest.approx(0.1, abs=0.01)
    assert tr.factors() == pytest.approx(c, rel=0.12)  # the covariance factor


def test_long_run_miss_rate_is_bounded_for_any_sequence():
    """|mean(err) - alpha| <= (max q - min q) / (eta T), on a sequence built to fool it."""
    cfg = TrackerConfig(rate=0.02)
    tr = QuantileTracker(1, cfg)
    t = np.arange(4000)
    scores = np.where((t // 300) % 2 == 0, 50.0, 0.2) * (1 + 0.5 * np.sin(t))  # regimes
    errs, qs = [], [tr.q[1, 0]]
    for s in scores:
        errs.append(np.log(s) > tr.q[1, 0])
        tr.update(np.array([s]))
        qs.append(tr.q[1, 0])
    assert tr.clipped == 0
    bound = (max(qs) - min(qs)) / (cfg.rate * len(scores))
    assert abs(np.mean(errs) - 0.1) <= bound + 1e-12
    assert bound < 0.08  # (the regimes are 5.5 apart in the log: the bound is not empty)


def test_tracker_is_capped():
    tr = QuantileTracker(3, TrackerConfig(rate=0.5, cap=10.0))
    for _ in range(200):
        tr.update(np.full(3, 1e300))
    assert np.all(np.isfinite(tr.thresholds())) and tr.clipped > 0
    assert tr.factors() == pytest.approx(10.0)
    for _ in range(2000):
        tr.update(np.zeros(3))
    assert tr.factors() == pytest.approx(0.1)


@pytest.mark.parametrize("kw", [{"rate": 0}, {"rate": np.nan}, {"cap": 1.0},
                                {"levels": (0.5,)}, {"levels": (0.9, 1.0)}])
def test_tracker_config_is_validated(kw):
    with pytest.raises(ValueError):
        TrackerConfig(**kw)


def _stream(n=60, steps=4, seed=0, sources=2):
    rng = np.random.default_rng(seed)
    return S.Stream(rng.chisquare(2, (n, steps)) * 3, np.ones((n, steps)),
                    rng.integers(0, sources, n), rng.integers(0, 40, n))


def test_stream_scores_a_window_only_after_its_truth():
    """A window's thresholds never depend on a window that resolves after its prediction
    frame, nor on its own score."""
    st = _stream()
    thr, _ = S.run(st)
    key = list(zip(st.source, st.frame))
    resolve = list(zip(st.source, st.frame + st.steps))
    for i in range(len(st.m2)):
        later = np.array([resolve[j] > key[i] for j in range(len(st.m2))])
        m2 = st.m2.copy()
        m2[later] = 1e6  # what is not yet known cannot change what is predicted at i
        again, _ = S.run(S.Stream(m2, st.det, st.source, st.frame))
        np.testing.assert_array_equal(again[i], thr[i])
        assert later[i]


def test_stream_resolves_at_t_plus_f_and_recordings_in_order():
    steps = 3
    m2 = np.full((4, steps), 100.0)  # every update a miss: each raises the thresholds
    st = S.Stream(m2, np.ones((4, steps)), np.array([0, 0, 0, 1]), np.array([0, 2, 3, 0]))
    thr, tr = S.run(st)
    start = QuantileTracker(steps).thresholds()
    np.testing.assert_array_equal(thr[0], start)
    np.testing.assert_array_equal(thr[1], start)  # frame 2 < 0 + 3: not resolved yet
    assert np.all(thr[2] > start)  # frame 3 = 0 + 3: resolved first
    assert np.all(thr[3] > thr[2])  # the next recording: all of the first resolved
    assert tr.updates == 3  # the last one resolves after the stream ends
    warm = S.warmed(S.Stream(m2[:3], st.det[:3], st.source[:3], st.frame[:3]), 3)
    np.testing.assert_array_equal(warm.thresholds(), thr[2])


def test_coverage_and_area_by_hand():
    st = S.Stream(np.array([[1.0, 5.0], [3.0, 0.5]]), np.array([[4.0, 4.0], [1.0, 1.0]]),
                  np.zeros(2, int), np.zeros(2, int))
    doc = S.coverage(st, S.offline_thresholds(st))
    q = chi2_2(0.9)
    assert doc["coverage"]["0.9"] == 0.75  # 5.0 > 4.605
    assert doc["coverage_by_step"]["0.9"] == [1.0, 0.5]
    assert doc["area90"] == pytest.approx(np.pi * q * (2 + 2 + 1 + 1) / 4)
    assert doc["coverage"]["0.5"] == 0.5  # 1.386: 1.0 and 0.5 inside


def test_online_covariance_scales_by_the_tracked_factor():
    covs = np.broadcast_to(np.eye(2), (2, 1, 3, 2, 2)).copy()
    thr = np.broadcast_to(chi2_2(np.array([0.5, 0.9, 0.95]))[None, :, None], (2, 3, 3)).copy()
    thr[1, 1] *= 2.0
    out = S.online_covariance(covs, thr)
    np.testing.assert_allclose(out[0], covs[0])
    np.testing.assert_allclose(out[1], 2 * covs[1])


def test_evaluate_online_json(interaction_root, tmp_path, capsys):
    """The shipped ensemble as a stream on one FT validation file: the keys scripts read,
    every window in the minutes, the online coverage its own (the tracker's) figure."""
    from phmcts.commands.cli import main
    args = ["evaluate", "--data-root", str(interaction_root), "--scenario",
            "DR_USA_Roundabout_FT", "--files", "3", "--json", "--cache-dir", str(tmp_path)]
    assert main(args + ["--calibration", "online", "--plot-time",
                        str(tmp_path / "t.png")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["calibration"] == "online"
    cal = doc["calibrations"]
    assert set(cal) == {"banded", "scalar", "none", "online", "oracle"}
    assert doc["model"]["coverage"] == cal["online"]["coverage"]
    assert doc["model"]["area90"] == cal["online"]["area90"] > 0
    assert cal["oracle"]["coverage"]["0.9"] == pytest.approx(0.9, abs=0.01)
    assert sum(r["windows"] for r in doc["coverage_over_time"]) == doc["windows"]
    assert doc["online"]["updates"] <= doc["windows"]
    assert (tmp_path / "t.png").stat().st_size > 1000
    assert main(args) == 0
    off = json.loads(capsys.readouterr().out)
    assert off["calibration"] == "banded" and off["calibrations"] == cal
    assert off["model"]["minADE6"] == doc["model"]["minADE6"]


def _calibration(scene):
    from phmcts.wiring.online import LoopCalibration
    return LoopCalibration(QuantileTracker(30), scene.tracks())


def _from_truth(track, frame, shift=0.0):
    from data.prediction import Prediction
    i = track.index(frame)
    fut = track.xy[i + 1:i + 31] + shift
    return Prediction(fut[None], np.ones(1), np.broadcast_to(0.01 * np.eye(2), (1, 30, 2, 2)),
                      0.1, frame * 0.1, track.track_id)


def test_loop_calibration_scores_traffic_only_once_resolved(synthetic_scene):
    """A traffic prediction made at frame t feeds the tracker at the first refresh at or
    after t + 30, against the recorded track; far off, it widens the next predictions."""
    cal = _calibration(synthetic_scene)
    track = synthetic_scene.tracks().tracks()[0]
    t = track.first_frame + 10
    p = _from_truth(track, t, shift=5.0)  # 5 m off: a miss at every step
    cal.feed(t, [p])
    cal.feed(t + 29, [])
    assert cal.tracker.updates == 0 and len(cal.pending) == 1
    cal.feed(t + 30, [])
    assert cal.tracker.updates == 1 and not cal.pending
    assert np.all(cal.tracker.factors() > 1)
    scaled = cal.scaled(_from_truth(track, t))
    np.testing.assert_allclose(scaled.covs[0, :, 0, 0], 0.01 * cal.tracker.factors())
    exact = _calibration(synthetic_scene)
    exact.feed(t, [_from_truth(track, t)])
    exact.feed(t + 40, [])
    assert np.all(exact.tracker.factors() < 1)  # inside every ellipse: they narrow


def test_loop_calibration_drops_a_vehicle_that_left(synthetic_scene):
    cal = _calibration(synthetic_scene)
    track = synthetic_scene.tracks().tracks()[0]
    late = track.last_frame - 31
    p = _from_truth(track, late)
    from dataclasses import replace
    cal.feed(late + 5, [replace(p, t0=(late + 5) * 0.1)])  # held as made 5 frames later
    cal.feed(late + 40, [])
    assert cal.tracker.updates == 0 and not cal.pending


def test_loop_warm_start_uses_only_what_resolved_before_the_start(synthetic_scene):
    from phmcts.wiring import online
    from phmcts.wiring.sources import FileData
    fd = FileData("synthetic", 0, synthetic_scene.tracks(), synthetic_scene.road_map)
    from phmcts.wiring.adapters import DEFAULT_CHECKPOINT
    st = online.file_stream(fd, str(DEFAULT_CHECKPOINT))
    frame = int(np.median(st.frame)) + 30
    cal = online.loop_calibration("online", fd, frame)
    assert cal.warm_updates == int(np.sum(st.frame + 30 <= frame)) > 0
    assert online.loop_calibration("banded", fd, frame) is None
    assert online.summary(None) == {"kind": "banded"}
    with pytest.raises(ValueError):
        online.loop_calibration("oracle", fd, frame)



def test_simulate_and_experiment_with_online_calibration(interaction_root, tmp_path, capsys):
    """EP, predicted traffic: the loop's tracker is warmed on the file and fed in the loop
    (predictions at 0-0.5 s resolve by 3.5 s); the experiments record it per loop."""
    from phmcts.commands.cli import main
    args = ["simulate", "--data-root", str(interaction_root), "--scenario",
            "DR_USA_Roundabout_EP", "--file", "0", "--pair", "3", "--setting",
            "both-egoistic", "--duration", "3.6", "--iterations", "1000", "--json"]
    assert main(args + ["--calibration", "online"]) == 0
    cal = json.loads(capsys.readouterr().out)["calibration"]
    assert cal["kind"] == "online" and cal["loop_updates"] > 0 and cal["warm_updates"] > 0
    assert 0.01 <= cal["factor90_mean"] <= 100
    out = tmp_path / "cl"
    assert main(["experiment", "closed-loop", "--data-root", str(interaction_root),
                 "--scenario", "DR_USA_Roundabout_EP", "--split", "all", "--pairs", "1",
                 "--presets", "both-egoistic", "--quick", "--calibration", "online",
                 "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["settings"]["calibration"] == "online"
    assert all(r["calibration"]["kind"] == "online" for r in doc["records"])
