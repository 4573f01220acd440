"""Batched inference of a trained ensemble, returning :class:`data.prediction.Prediction`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from data.constants import FRAME_DT
from data.maps import RoadMap
from data.prediction import Prediction

from .checkpoint import load_members
from .ensemble import combine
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
                    batch_size: int = 2048):
        """Per-member world-frame outputs: ``modes [M, B, K, F, 2]``, ``probs [M, B, K]``,
        ``covs [M, B, K, F, 2, 2]`` (numpy)."""
        chunks = self._chunks if chunks is None else chunks
        n = len(samples["origin"])
        outs = []
        for net in self.nets:
            parts = []
            for a in range(0, n, batch_size):
                b = {k: torch.from_numpy(np.ascontiguousarray(v[a:a + batch_size]))
                     for k, v in samples.items() if k in _INPUT_KEYS}
                mu, sigma, rho, logits = net(agent_frame(b, chunks))
                world, cov = to_world(mu, sigma, rho, b["origin"], b["heading"])
                parts.append((world.double().numpy(), torch.softmax(logits.double(), -1).numpy(),
                              cov.double().numpy()))
            outs.append([np.concatenate([p[i] for p in parts]) for i in range(3)])
        return tuple(np.stack([o[i] for o in outs]) for i in range(3))

    @property
    def cov_scale(self) -> float:
        """The dev-set covariance calibration of the combined ensemble (1 if none)."""
        return float(self.meta.get("cov_scale", 1.0)) if len(self.nets) > 1 else 1.0

    def predict_arrays(self, samples: dict, chunks: torch.Tensor | None = None):
        """The combined, calibrated ensemble: ``modes [B, K, F, 2]``, ``probs [B, K]``,
        ``covs [B, K, F, 2, 2]``."""
        return self.combine(self.members_raw(samples, chunks))

    def combine(self, raw: tuple):
        modes, probs, covs = combine(*raw)
        return modes, probs, covs * self.cov_scale

    def predict(self, samples: dict, agent_ids, t0s) -> list[Prediction]:
        """One :class:`Prediction` per sample (``t0s``: current timestamps in s)."""
        modes, probs, covs = self.predict_arrays(samples)
        covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
        return [Prediction(modes[i], probs[i], covs[i], FRAME_DT, float(t0s[i]),
                           int(agent_ids[i])) for i in range(len(modes))]


_INPUT_KEYS = ("origin", "heading", "hist", "hist_mask", "nbr", "nbr_mask", "lanes")
