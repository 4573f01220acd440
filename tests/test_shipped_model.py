"""The shipped ensemble: loads safely, is small, and predicts well on a held-out real file."""

import numpy as np
import torch

from models.checkpoint import read_checkpoint
from models.predictor import EnsemblePredictor
from phmcts.wiring.adapters import DEFAULT_CHECKPOINT
from training.evaluate import EVAL_STRIDE, constant_velocity, member_nll, score
from training.windows import build_windows


VAL = {"DR_USA_Roundabout_FT": [3, 4, 10, 13, 18, 21, 29, 34, 40, 45],
       "DR_USA_Intersection_MA": [4, 9, 15, 19]}


def test_shipped_checkpoint_is_small_and_complete():
    assert DEFAULT_CHECKPOINT.stat().st_size < 20 * 2 ** 20
    doc = read_checkpoint(DEFAULT_CHECKPOINT)
    assert len(doc["members"]) == 4 and "resume" not in doc
    meta = doc["meta"]
    assert meta["cov_calibration"]["level"] == 0.9 and meta["cov_scale"] > 0
    assert meta["threads"] == 2 and doc["config"]["lane_encoder"] == "flat"
    # one ensemble for the roundabout and the junction; EP and EP0 never seen
    assert sorted(meta["scenarios"]) == ["DR_USA_Intersection_MA", "DR_USA_Roundabout_FT"]
    for scenario, val in VAL.items():  # validation files never trained on
        used = set(meta["train_files"][scenario]) | set(meta["dev_files"][scenario])
        assert used and not used & set(val)


def test_the_roundabout_only_ensemble_of_issue_17_still_ships():
    """``ensemble_ft.pt``, the runs made before the junction joined: trained in under
    30 min on 2 threads (issue 17)."""
    meta = read_checkpoint(DEFAULT_CHECKPOINT.parent / "ensemble_ft.pt")["meta"]
    assert meta["train_wall_s"] < 1800 and meta["threads"] == 2
    assert meta["scenarios"] == ["DR_USA_Roundabout_FT"]


def _scored(root, tmp_path, scenario: str, file: int):
    """The shipped ensemble on one track file: ``(metrics, constant velocity, best
    member's NLL)``."""
    pred = EnsemblePredictor.load(DEFAULT_CHECKPOINT)
    ws = build_windows(root, {scenario: [file]}, pred.cfg.features, EVAL_STRIDE, tmp_path,
                       progress=False)
    raw = pred.members_raw(ws.samples, torch.from_numpy(ws.chunks))
    m = score(*pred.combine(raw, ws.samples), ws.samples)
    return m, constant_velocity(ws.samples), min(member_nll(raw, ws.samples))


def test_shipped_model_on_a_validation_file(interaction_root, tmp_path):
    m, cv, best = _scored(interaction_root, tmp_path, "DR_USA_Roundabout_FT", 3)
    assert m["minFDE6"] < 0.4 * cv["FDE"]
    assert m["minADE6"] < m["ADE1"] and m["MR6"] < 0.4
    assert 0.85 <= m["coverage"]["0.9"] <= 0.95
    assert m["NLL"] < best and np.isfinite(m["NLL"])


def test_shipped_model_on_an_unseen_roundabout(interaction_root, tmp_path):
    """One EP file (a layout never trained on): errors well below constant velocity and
    the ensemble's NLL below its best member's (issue 17, item 2)."""
    m, cv, best = _scored(interaction_root, tmp_path, "DR_USA_Roundabout_EP", 0)
    assert m["minFDE6"] <= 0.3 * cv["FDE"] and m["NLL"] < best


def test_shipped_model_on_a_junction_validation_file(interaction_root, tmp_path):
    """MA file 004 (a validation file of the all-way-stop junction): issue 31's bound on
    the error, and ellipses that hold about 90%."""
    m, cv, best = _scored(interaction_root, tmp_path, "DR_USA_Intersection_MA", 4)
    assert m["minFDE6"] <= 0.25 * cv["FDE"]
    assert 0.85 <= m["coverage"]["0.9"] <= 0.95
    assert m["NLL"] < best
