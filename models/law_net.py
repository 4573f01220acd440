"""The learned law of the opponent's first action, ``pi_theta(a | x, gamma_O, gamma_E)``.

An ensemble of small MLPs over the game's features ``x [F]`` (:mod:`planner.inference.law`,
standardised with the training set's mean and spread), the candidate's gamma and the
ego's gamma; where the features hold a probe search, also per candidate and action the
inputs ``u_a(gamma_O)`` read from it (``LawNetConfig.per_action``), which reach that
action's logit directly too: ``f_m,a = MLP_m(x, u, gamma_O, gamma_E)_a + w_m^T
u_a(gamma_O)``. Each member gives ``softmax(f_m)``; the ensemble's law is the members'
mean, mixed with a probability floor:

.. math::

    \\pi_\\theta(a) = (1 - \\epsilon)\\,\\frac{1}{M}\\sum_m \\mathrm{softmax}(f_m / \\tau)_a
    + \\frac{\\epsilon}{A}

``tau`` is one temperature fitted after training on held-out loops (a network is more
sure on the states it was trained on than on new ones; :mod:`training.law`), and
``epsilon`` (``LawNetConfig.floor``) bounds what one observation can tell at ``(1 -
epsilon + epsilon / A) / (epsilon / A)`` against an action the net thinks impossible.
Members are trained with the soft cross-entropy to the empirical law of the searches'
first actions (:mod:`training.law`), whose minimiser is the law over the search's seeds.

Checkpoints (:func:`save_law`, :func:`load_law`) are plain dicts of tensors and types
read with ``weights_only=True``, written atomically; a bad file raises
:class:`~models.checkpoint.CheckpointError` with one line.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .checkpoint import CheckpointError, load_doc, save_doc

FORMAT, VERSION = "phmcts-law", 1
MAX_WIDTH = 4096  # inputs and hidden units: a config beyond is not a law this machine holds


@dataclass(frozen=True)
class LawNetConfig:
    """``n_features``: the net's inputs per row, the game's features and then ``n_actions
    x per_action`` inputs per candidate and action (action-major; 0: none), which also
    reach each action's logit through one linear map shared by the actions;
    ``probe_iterations``: the budget of the probe search the features hold (0: none)."""

    n_features: int
    n_actions: int = 6
    hidden: int = 96
    layers: int = 3
    floor: float = 0.01
    per_action: int = 0
    probe_iterations: int = 0

    def __post_init__(self) -> None:
        ints = ("n_features", "n_actions", "hidden", "layers", "per_action",
                "probe_iterations")
        if any(isinstance(getattr(self, k), bool) or not isinstance(getattr(self, k), int)
               for k in ints) or not isinstance(self.floor, (int, float)):
            raise ValueError(f"{', '.join(ints)} must be integers and floor a number")
        if not (1 <= self.n_features <= MAX_WIDTH and 1 <= self.n_actions <= 8):
            raise ValueError(f"1 <= n_features <= {MAX_WIDTH} and 1 <= n_actions <= 8 "
                             "are required")
        if not (1 <= self.hidden <= MAX_WIDTH and 1 <= self.layers <= 16
                and 0 <= self.floor < 1):
            raise ValueError(f"1 <= hidden <= {MAX_WIDTH}, 1 <= layers <= 16 and 0 <= "
                             "floor < 1 are required")
        if not (self.per_action >= 0 and 0 <= self.probe_iterations <= 10_000_000
                and self.n_actions * self.per_action < self.n_features):
            raise ValueError("per_action >= 0 (fewer inputs than n_features) and "
                             "0 <= probe_iterations <= 10,000,000 are required")

    @property
    def n_state(self) -> int:
        """The features of the game per state (before the per-candidate inputs)."""
        return self.n_features - self.n_actions * self.per_action


class LawNet(nn.Module):
    """One member: ``logits [B, A]`` from ``x [B, F]`` (standardised) and ``g [B, 2]``
    (the candidate's and the ego's gamma)."""

    def __init__(self, cfg: LawNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        dims = [cfg.n_features + 2] + [cfg.hidden] * cfg.layers
        blocks = []
        for a, b in zip(dims[:-1], dims[1:]):
            blocks += [nn.Linear(a, b), nn.SiLU()]
        self.body = nn.Sequential(*blocks)
        self.head = nn.Linear(cfg.hidden, cfg.n_actions)
        # each action's own inputs straight to its logit, one map for all actions
        self.skip = nn.Linear(cfg.per_action, 1, bias=False) if cfg.per_action else None
        # the logits' temperature, fitted after training on held-out loops (1: none)
        self.register_buffer("temperature", torch.ones(1))

    def forward(self, x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        out = self.head(self.body(torch.cat([x, g], dim=1)))
        if self.skip is not None:
            own = x[:, self.cfg.n_state:].reshape(len(x), self.cfg.n_actions, -1)
            out = out + self.skip(own)[..., 0]
        return out / self.temperature


def law_probs(nets: list[LawNet], floor: float, x: torch.Tensor, g: torch.Tensor
              ) -> torch.Tensor:
    """``pi [B, A]``: the ensemble's floored law (module docstring)."""
    p = torch.stack([torch.softmax(n(x, g), dim=1) for n in nets]).mean(0)
    return (1 - floor) * p + floor / p.shape[1]


class LearnedLaw:
    """The :class:`planner.inference.OpponentLaw` of a trained ensemble: every candidate's law
    in one batched call (numpy in, numpy out)."""

    def __init__(self, cfg: LawNetConfig, nets: list[LawNet], mean: np.ndarray,
                 scale: np.ndarray, meta: dict | None = None, derive=None) -> None:
        if (derive is None) != (cfg.per_action == 0):
            raise ValueError("a law with per-candidate inputs needs their derive "
                             "function, and only such a law")
        self.cfg, self.nets, self.meta = cfg, [n.eval() for n in nets], meta or {}
        self.mean = torch.as_tensor(np.asarray(mean), dtype=torch.float32)
        self.scale = torch.as_tensor(np.asarray(scale), dtype=torch.float32)
        self.derive = derive
        self.probe_iterations = cfg.probe_iterations

    @classmethod
    def load(cls, path: str | Path, derive=None) -> "LearnedLaw":
        """``derive(features [F], gammas [M]) -> [M, A per_action]``: the per-candidate
        inputs, for a law that has them (the composition root hands it in)."""
        return cls(*load_law(path), derive=derive)

    def batch(self, features: np.ndarray, gammas: np.ndarray, gamma_ego: np.ndarray
              ) -> np.ndarray:
        """``pi [B, A]`` for rows of ``features [B, F]``, ``gammas [B]``, ``gamma_ego [B]``."""
        x = (torch.as_tensor(np.asarray(features), dtype=torch.float32) - self.mean) \
            / self.scale
        g = torch.stack([torch.as_tensor(np.asarray(gammas), dtype=torch.float32),
                         torch.as_tensor(np.asarray(gamma_ego), dtype=torch.float32)], 1)
        with torch.inference_mode():
            return law_probs(self.nets, self.cfg.floor, x, g).double().numpy()

    def __call__(self, features: np.ndarray, gammas: np.ndarray, gamma_ego: float
                 ) -> np.ndarray:
        f = np.asarray(features, dtype=float)
        if f.shape != (self.cfg.n_state,):
            raise ValueError(f"the law takes {self.cfg.n_state} features, got {f.shape}")
        m = len(gammas)
        x = np.tile(f, (m, 1))
        if self.derive is not None:
            x = np.concatenate([x, self.derive(f, np.asarray(gammas, dtype=float))], 1)
        return self.batch(x, gammas, np.full(m, gamma_ego))


def save_law(path: str | Path, cfg: LawNetConfig, nets: list[LawNet], mean: np.ndarray,
             scale: np.ndarray, meta: dict) -> Path:
    """Writes the ensemble atomically (a temporary file in the same folder, renamed)."""
    doc = {"format": FORMAT, "version": VERSION, "config": asdict(cfg),
           "members": [n.state_dict() for n in nets],
           "mean": torch.as_tensor(np.asarray(mean), dtype=torch.float64),
           "scale": torch.as_tensor(np.asarray(scale), dtype=torch.float64),
           "meta": json.loads(json.dumps(meta, default=str))}
    return save_doc(path, doc)


def load_law(path: str | Path):
    """``(cfg, nets, mean [F], scale [F], meta)`` of a law checkpoint, validated."""
    path = Path(path)
    doc = load_doc(path, FORMAT, VERSION, "law checkpoint")
    try:
        cfg = LawNetConfig(**doc["config"])
        mean, scale = doc["mean"].numpy(), doc["scale"].numpy()
        if mean.shape != (cfg.n_features,) or scale.shape != (cfg.n_features,) \
                or not (np.all(np.isfinite(mean)) and np.all(np.isfinite(scale))
                        and np.all(scale > 0)):
            raise ValueError("feature mean/scale do not match n_features or are not "
                             "finite and positive")
        nets = []
        for m, state in enumerate(doc["members"]):
            net = LawNet(cfg)
            net.load_state_dict(state)
            if not all(bool(torch.isfinite(t).all()) for t in net.state_dict().values()):
                raise ValueError(f"member {m} has weights that are not finite")
            nets.append(net)
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
        raise CheckpointError(f"{path}: invalid law checkpoint "
                              f"({type(e).__name__}: {str(e).splitlines()[0]})") from None
    if not nets:
        raise CheckpointError(f"{path} holds no trained member")
    return cfg, nets, mean, scale, doc.get("meta", {})
