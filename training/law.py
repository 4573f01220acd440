"""Fitting the learned law (:mod:`models.law_net`) to the planner's own searches.

The data are rows ``(x [F], gamma_O, gamma_E, counts [A])``: a state of the opponent's
game, a candidate gamma, the ego's gamma and how often searches of that game at that
gamma took each first action (one row per (state, gamma); several seeds add up).
Each member minimises the soft cross-entropy

.. math::

    L(\\theta) = -\\frac{1}{\\sum_r n_r} \\sum_r \\sum_a c_{ra} \\log \\pi_\\theta(a \\mid x_r,
    \\gamma_{O,r}, \\gamma_{E,r}),

``c_ra`` the counts and ``n_r`` their sum: the minimiser is the law over the search's
seeds, which no single search gives (a search's argmax is one draw of it). Whole loops
(``groups``) are held out for the dev loss that picks each member's epoch, so near-equal
consecutive states never sit on both sides. Members differ by initialisation and the
order of the batches (seeded). Then one temperature ``tau`` of the members' logits is
fitted on the dev loops (:func:`calibrate`): a network is surer on the states it was
trained on than on new ones, and an overconfident law lets a flatter candidate win the
likelihood where the sharp one errs.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from models.law_net import LawNet, LawNetConfig, law_probs


@dataclass(frozen=True)
class LawTrainConfig:
    members: int = 3
    epochs: int = 60
    batch: int = 512
    lr: float = 2e-3
    weight_decay: float = 1e-4
    dev_share: float = 0.15
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.members >= 1 and self.epochs >= 1 and self.batch >= 1):
            raise ValueError("members, epochs and batch must be >= 1")
        if not (self.lr > 0 and self.weight_decay >= 0 and 0 < self.dev_share < 1):
            raise ValueError("lr > 0, weight_decay >= 0 and 0 < dev_share < 1 are required")


@dataclass(frozen=True)
class LawFit:
    """The fitted ensemble with its standardisation and each member's dev loss."""

    nets: list
    mean: np.ndarray
    scale: np.ndarray
    dev_nats: list
    epochs: list
    rows: int
    wall_s: float
    temperature: float = 1.0
    ensemble_dev_nats: tuple = (None, None)  # before and after the temperature


def soft_cross_entropy(p: torch.Tensor, counts: torch.Tensor) -> torch.Tensor:
    """Mean nats per search of the laws ``p [B, A]`` on the ``counts [B, A]``."""
    return -(counts * torch.log(p)).sum() / counts.sum()


def split_groups(groups: np.ndarray, share: float, rng: np.random.Generator) -> np.ndarray:
    """``[R]`` bool: the rows whose group (loop) is held out for dev: ``share`` of the
    groups, at least one and never all; with a single group, ``share`` of its rows."""
    groups = np.asarray(groups)
    ids = np.unique(groups)
    if len(ids) < 2:
        dev = np.zeros(len(groups), bool)
        dev[rng.permutation(len(groups))[:max(1, int(round(share * len(groups))))]] = True
        return dev
    n = min(max(1, int(round(share * len(ids)))), len(ids) - 1)
    return np.isin(groups, rng.choice(ids, size=n, replace=False))


def _tensors(x, g, c, rows):
    return (torch.as_tensor(x[rows], dtype=torch.float32),
            torch.as_tensor(g[rows], dtype=torch.float32),
            torch.as_tensor(c[rows], dtype=torch.float32))


def _member(cfg: LawNetConfig, tc: LawTrainConfig, train, dev, seed: int):
    torch.manual_seed(seed)
    net = LawNet(cfg)
    opt = torch.optim.AdamW(net.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, tc.epochs)
    gen = torch.Generator().manual_seed(seed)
    best, best_state, best_epoch = np.inf, None, 0
    n = len(train[0])
    for epoch in range(tc.epochs):
        net.train()
        for idx in torch.randperm(n, generator=gen).split(tc.batch):
            loss = soft_cross_entropy(law_probs([net], cfg.floor, train[0][idx],
                                                train[1][idx]), train[2][idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
        sched.step()
        net.eval()
        with torch.no_grad():
            d = float(soft_cross_entropy(law_probs([net], cfg.floor, dev[0], dev[1]), dev[2]))
        if d < best:
            best, best_state, best_epoch = d, copy.deepcopy(net.state_dict()), epoch + 1
    net.load_state_dict(best_state)
    return net.eval(), best, best_epoch


def fit_law(x: np.ndarray, gammas: np.ndarray, counts: np.ndarray, groups: np.ndarray,
            cfg: LawNetConfig, tc: LawTrainConfig, progress=None) -> LawFit:
    """Fits ``tc.members`` members on rows ``x [R, F]``, ``gammas [R, 2]`` (candidate,
    ego), ``counts [R, A]`` grouped by loop ``groups [R]``; ``progress(member)`` is called
    after each member."""
    t0 = time.perf_counter()
    x, g, c = (np.asarray(a, dtype=float) for a in (x, gammas, counts))
    if x.ndim != 2 or x.shape[1] != cfg.n_features or c.shape != (len(x), cfg.n_actions) \
            or g.shape != (len(x), 2) or len(groups) != len(x):
        raise ValueError("rows need x [R, F], gammas [R, 2], counts [R, A] and groups [R]")
    if len(x) < 2 or np.any(c.sum(1) <= 0):
        raise ValueError("at least two rows, each with a positive count, are needed")
    rng = np.random.default_rng(tc.seed)
    dev_rows = split_groups(np.asarray(groups), tc.dev_share, rng)
    mean = x[~dev_rows].mean(0)
    scale = np.maximum(x[~dev_rows].std(0), 1e-3)
    xs = (x - mean) / scale
    train, dev = _tensors(xs, g, c, ~dev_rows), _tensors(xs, g, c, dev_rows)
    nets, devs, epochs = [], [], []
    for m in range(tc.members):
        net, d, e = _member(cfg, tc, train, dev, tc.seed * 1000 + m)
        nets.append(net)
        devs.append(d)
        epochs.append(e)
        if progress is not None:
            progress(m)
    temp, before, after = calibrate(nets, cfg.floor, dev)
    return LawFit(nets, mean, scale, devs, epochs, len(x), time.perf_counter() - t0, temp,
                  (round(before, 4), round(after, 4)))


TEMPERATURES = np.exp(np.linspace(np.log(0.5), np.log(4.0), 61))


def calibrate(nets: list, floor: float, dev) -> tuple[float, float, float]:
    """Sets the members' logit temperature to the one of :data:`TEMPERATURES` that
    minimises the ensemble's soft cross-entropy on the held-out ``dev`` rows (the
    members pick their epochs on those rows too, so this reuses them, as temperature
    scaling does on a validation set); returns ``(tau, nats before, nats after)``."""
    def nats(tau: float) -> float:
        for n in nets:
            n.temperature.fill_(tau)
        with torch.no_grad():
            return float(soft_cross_entropy(law_probs(nets, floor, dev[0], dev[1]), dev[2]))
    before = nats(1.0)
    scores = [nats(float(t)) for t in TEMPERATURES]
    best = float(TEMPERATURES[int(np.argmin(scores))])
    return best, before, nats(best)


def config_dict(tc: LawTrainConfig) -> dict:
    return asdict(tc)
