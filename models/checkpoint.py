"""Ensemble checkpoints: state dicts + config + format version, never arbitrary pickles.

A checkpoint is a dict of plain types and tensors, read with ``torch.load(...,
weights_only=True)``::

    {"format": "phmcts-ensemble", "version": 1, "config": NetConfig.to_dict(),
     "members": [state_dict, ...], "meta": {...}, "resume": {...} (optional)}

Writes are atomic (a temporary file in the same folder, then a rename), so a crash never
leaves a truncated checkpoint behind. A corrupt, foreign or mismatched file raises
:class:`CheckpointError` with one line naming it.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import torch

from data.errors import DataError
from data.outputs import write_atomic

from .net import NetConfig, TrajectoryNet

FORMAT, VERSION = "phmcts-ensemble", 1


class CheckpointError(DataError):
    """A checkpoint that cannot be used."""


def save_checkpoint(path: str | Path, cfg: NetConfig, members: list[dict], meta: dict,
                    resume: dict | None = None) -> Path:
    plain = json.loads(json.dumps(meta, default=str))  # only plain types go in
    doc = {"format": FORMAT, "version": VERSION, "config": cfg.to_dict(),
           "members": members, "meta": plain}
    if resume is not None:
        doc["resume"] = resume
    return save_doc(path, doc)


def save_doc(path: str | Path, doc: dict) -> Path:
    """Writes a checkpoint's dict atomically (:func:`data.outputs.write_atomic`)."""
    return write_atomic(path, lambda tmp: torch.save(doc, tmp))


def load_doc(path: str | Path, fmt: str, version: int, what: str) -> dict:
    """The dict of a phmcts torch file of format ``fmt`` and ``version`` (``what`` names
    it in the one-line :class:`CheckpointError` a missing, corrupt, foreign or other
    version's file raises); read with ``weights_only=True``."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{what} {path} is a folder, not a checkpoint file")
    if not path.is_file():
        raise CheckpointError(f"{what} {path} not found")
    try:
        with warnings.catch_warnings():  # a refused pickle is reported below, once
            warnings.simplefilter("ignore")
            doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for a bad file
        raise CheckpointError(f"{what} {path} is corrupt or not a torch file "
                              f"({type(e).__name__})") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise CheckpointError(f"{path} is not a phmcts {what}")
    if doc.get("version") != version:
        raise CheckpointError(f"{path} has format version {doc.get('version')}, this "
                              f"phmcts reads version {version}")
    return doc


def read_checkpoint(path: str | Path) -> dict:
    """The checkpoint's dict, validated (format, version, config)."""
    path = Path(path)
    doc = load_doc(path, FORMAT, VERSION, "checkpoint")
    _check_schema(path, doc)
    try:
        doc["net_config"] = NetConfig.from_dict(doc["config"])
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise CheckpointError(f"{path} has an invalid config ({type(e).__name__}: {e})") \
            from None
    cal = doc["meta"].get("cov_calibration")
    steps = doc["net_config"].features.future
    if cal is not None and np.asarray(cal["scales"]).shape[1] != steps:
        raise CheckpointError(f"{path}: meta 'cov_calibration' has "
                              f"{np.asarray(cal['scales']).shape[1]} steps, the network {steps}")
    return doc


def _check_schema(path: Path, doc: dict) -> None:
    """The checkpoint's fields and their types, before anything reads them."""
    if not isinstance(doc.get("config"), dict):
        raise CheckpointError(f"{path}: field 'config' missing or not a dict")
    members = doc.get("members")
    if not isinstance(members, list):
        raise CheckpointError(f"{path}: field 'members' missing or not a list")
    for i, m in enumerate(members):
        if not isinstance(m, dict) or not all(
                isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in m.items()):
            raise CheckpointError(f"{path}: members[{i}] is not a state dict of tensors")
    if not isinstance(doc.get("meta"), dict):
        raise CheckpointError(f"{path}: field 'meta' missing or not a dict")
    if "resume" in doc and not isinstance(doc["resume"], dict):
        raise CheckpointError(f"{path}: field 'resume' is not a dict")
    _check_meta(path, doc["meta"])


def _check_meta(path: Path, meta: dict) -> None:
    """The metadata fields the predictor reads: ``train_config`` a dict with whole
    ``members``/``epochs``, ``cov_scale`` a finite positive number, ``cov_calibration``
    a valid :class:`models.calibration.CovCalibration`."""
    from .calibration import CovCalibration
    tc = meta.get("train_config", {})
    if not isinstance(tc, dict):
        raise CheckpointError(f"{path}: meta 'train_config' is not a dict")
    for k in ("members", "epochs"):
        if k in tc and (not isinstance(tc[k], int) or isinstance(tc[k], bool) or tc[k] < 1):
            raise CheckpointError(f"{path}: meta train_config.{k} is not a whole number >= 1")
    if "cov_scale" in meta and not _positive(meta["cov_scale"]):
        raise CheckpointError(f"{path}: meta 'cov_scale' is not a finite number > 0")
    if "cov_calibration" in meta:
        doc = meta["cov_calibration"]
        try:
            if not isinstance(doc, dict) or set(doc) != {"edges", "scales", "level"}:
                raise ValueError("keys edges, scales, level")
            cal = CovCalibration.from_meta(doc)
            if not (np.all(np.isfinite(cal.scales)) and np.all(np.isfinite(cal.edges))
                    and np.isfinite(cal.level)):
                raise ValueError("finite values")
        except (TypeError, ValueError, KeyError) as e:
            raise CheckpointError(f"{path}: meta 'cov_calibration' is invalid "
                                  f"({str(e).splitlines()[0]})") from None


def _positive(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) \
        and v > 0


def load_members(path: str | Path) -> tuple[NetConfig, list[TrajectoryNet], dict]:
    """The ensemble's networks (eval mode) and the checkpoint's metadata."""
    doc = read_checkpoint(path)
    cfg = doc["net_config"]
    nets = []
    for i, state in enumerate(doc["members"]):
        net = TrajectoryNet(cfg)
        want = net.state_dict()
        cast = [k for k, v in state.items() if k in want and hasattr(v, "dtype")
                and v.dtype != want[k].dtype]
        if cast:  # (load_state_dict would cast an int64 weight silently)
            raise CheckpointError(f"{path}: member {i}'s {cast[0]} is {state[cast[0]].dtype}, "
                                  f"the network's is {want[cast[0]].dtype}")
        try:
            net.load_state_dict(state)
        except (RuntimeError, KeyError, TypeError) as e:
            raise CheckpointError(f"{path}: member {i} does not match its config "
                                  f"({str(e).splitlines()[0]})") from None
        bad = [k for k, v in state.items() if v.is_floating_point() and not
               bool(torch.isfinite(v).all())]
        if bad:
            raise CheckpointError(f"{path}: member {i} has non-finite weights ({bad[0]})")
        nets.append(net.eval())
    if not nets:
        raise CheckpointError(f"{path} holds no trained member")
    return cfg, nets, doc.get("meta", {})


def provenance(meta: dict) -> dict:
    """How a checkpoint was made, from its metadata: ``{"train_wall_s", "threads",
    "members", "epochs", "files"}`` (``files``: the training files per scenario; None
    where the checkpoint predates the field: ``threads`` is recorded since 2026-12)."""
    cfg = meta.get("train_config", {})
    return {"train_wall_s": meta.get("train_wall_s"), "threads": meta.get("threads"),
            "members": cfg.get("members"), "epochs": cfg.get("epochs"),
            "files": meta.get("train_files")}

