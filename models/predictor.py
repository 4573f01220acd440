"""Batched inference of a trained ensemble, returning :class:`data.prediction.Prediction`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from data.constants import FRAME_DT
from data.maps import RoadMap
from data.prediction import Prediction

from .calibration import CALIBRATIONS, CovCalibration, current_speed
from .checkpoint import load_members
from .ensemble import combine_parts
from .features import LaneBank
from .net import NetConfig, TrajectoryNet, agent_frame, to_world


class EnsemblePredictor:
    """An ensemble bound to one map's lane bank (``with_map`` rebinds it)."""

    def __init__(self, cfg: NetConfig, nets: list[TrajectoryNet], meta: dict | None = None,
                 bank: LaneBank | None = None) -> None:
        self.cfg, self.nets, self.meta = cfg, nets, meta or {}
        self.bank = bank
        self._chunks = self._chunk_tensor(bank)

    def _chunk_tensor(self, bank: LaneBank | None) -> torch.Tensor:
        p = self.cfg.features.lane_points
        if bank is None or len(bank.chunks) == 0:
            return torch.zeros((1, p, 2))
        return torch.from_numpy(np.ascontiguousarray(bank.chunks, dtype=np.float32))

    @classmethod
    def load(cls, path: str | Path, road_map: RoadMap | None = None) -> "EnsemblePredictor":
        cfg, nets, meta = load_members(path)
        pred = cls(cfg, nets, meta)
        return pred.with_map(road_map) if road_map is not None else pred

    def with_map(self, road_map: RoadMap) -> "EnsemblePredictor":
        return EnsemblePredictor(self.cfg, self.nets, self.meta,
                                 LaneBank.from_map(road_map, self.cfg.features))

    @torch.inference_mode()
    def members_raw(self, samples: dict, chunks: torch.Tensor | None = None,
                    batch_size: int = 2048, context: bool = False):
        """Per-member world-frame outputs: ``modes [M, B, K, F, 2]``, ``probs [M, B, K]``,
        ``covs [M, B, K, F, 2, 2]`` (numpy); with ``context``, also every member's
        encoding of each sample side by side, ``[B, M d]`` (float32; :meth:`TrajectoryNet.
        encode`)."""
        chunks = self._chunks if chunks is None else chunks
        n = len(samples["origin"])
        parts, ctx = [[] for _ in self.nets], []
        for a in range(0, n, batch_size):
            b = {k: torch.from_numpy(np.ascontiguousarray(v[a:a + batch_size]))
                 for k, v in samples.items() if k in _INPUT_KEYS}
            x = agent_frame(b, chunks)  # (once for all members)
            hs = [net.encode(x) for net in self.nets]
            for m, net in enumerate(self.nets):
                mu, sigma, rho, logits = net(x, hs[m])
                world, cov = to_world(mu, sigma, rho, b["origin"], b["heading"])
                parts[m].append((world.double().numpy(),
                                 torch.softmax(logits.double(), -1).numpy(),
                                 cov.double().numpy()))
            ctx.append(torch.cat(hs, -1).float().numpy())
        outs = [[np.concatenate([p[i] for p in ps]) for i in range(3)] for ps in parts]
        raw = tuple(np.stack([o[i] for o in outs]) for i in range(3))
        return raw + (np.concatenate(ctx),) if context else raw

    @property
    def calibration(self) -> CovCalibration | None:
        """The dev-set calibration of the whole ensemble's covariances (None: none, or a
        subset of the members, or a checkpoint from before it; see ``cov_scale``)."""
        doc = self.meta.get("cov_calibration")
        return CovCalibration.from_meta(doc) if doc and self._whole() else None

    @property
    def cov_scale(self) -> float:
        """The scalar calibration of checkpoints from before :attr:`calibration` (1 if
        none)."""
        return float(self.meta.get("cov_scale", 1.0)) if self._whole() else 1.0

    def with_calibration(self, mode: str) -> "EnsemblePredictor":
        """This ensemble with calibration ``mode``: ``"banded"`` (as fitted, the default),
        ``"scalar"`` (the previous single scale) or ``"none"`` (the raw combination)."""
        if mode not in CALIBRATIONS:
            raise ValueError(f"calibration: one of {', '.join(CALIBRATIONS)}")
        drop = {"banded": (), "scalar": ("cov_calibration",),
                "none": ("cov_calibration", "cov_scale")}[mode]
        meta = {k: v for k, v in self.meta.items() if k not in drop}
        return EnsemblePredictor(self.cfg, self.nets, meta, self.bank)

    @property
    def calibration_name(self) -> str:
        """Which calibration :meth:`combine` applies: one of ``CALIBRATIONS``."""
        if self.calibration is not None:
            return "banded"
        return "scalar" if self.cov_scale != 1 else "none"

    def _whole(self) -> bool:
        return len(self.nets) > 1 and len(self.nets) == self.meta.get(
            "train_config", {}).get("members", len(self.nets))

    def predict_arrays(self, samples: dict, chunks: torch.Tensor | None = None):
        """The combined, calibrated ensemble: ``modes [B, K, F, 2]``, ``probs [B, K]``,
        ``covs [B, K, F, 2, 2]``."""
        return self.combine(self.members_raw(samples, chunks), samples)

    def predict_with_context(self, samples: dict) -> tuple:
        """:meth:`predict_arrays` and the members' encodings ``[B, M d]`` (one pass)."""
        *raw, ctx = self.members_raw(samples, context=True)
        return self.combine(tuple(raw), samples) + (ctx,)

    def combine(self, raw: tuple, samples: dict):
        """Combined members (:func:`models.ensemble.combine_parts`), calibrated for the
        samples' current speeds."""
        modes, probs, aleatoric, epistemic = combine_parts(*raw)
        return modes, probs, self.covariance(aleatoric, epistemic, samples)

    def covariance(self, aleatoric: np.ndarray, epistemic: np.ndarray,
                   samples: dict) -> np.ndarray:
        """The calibrated ``[B, K, F, 2, 2]`` from the members' own part and their spread
        (same shape, :func:`models.ensemble.combine_parts`)."""
        cal = self.calibration
        if cal is not None:
            return cal.apply(aleatoric, epistemic, current_speed(samples))
        return (aleatoric + epistemic) * self.cov_scale

    def predict(self, samples: dict, agent_ids, t0s) -> list[Prediction]:
        """One :class:`Prediction` per sample (``t0s``: current timestamps in s)."""
        modes, probs, covs = self.predict_arrays(samples)
        covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
        return [Prediction(modes[i], probs[i], covs[i], FRAME_DT, float(t0s[i]),
                           int(agent_ids[i])) for i in range(len(modes))]


_INPUT_KEYS = ("origin", "heading", "hist", "hist_mask", "nbr", "nbr_mask", "lanes")
