"""Training a deep ensemble of :class:`models.net.TrajectoryNet`.

Data: windows (1 s history + 3 s future) every ``stride`` frames of the official
*training* files of the chosen scenarios; the official validation files never enter.
The last ``dev_fraction`` of each scenario's training files (at least one) is held out
as the *dev* set whose metrics are logged every epoch; it is not used for fitting or for
choosing anything (the last epoch's weights are kept).

Each member m is trained with seed ``seed + m`` (initialisation and batch order): Adam,
cosine learning-rate decay over all its steps, the winner-takes-all loss of
:func:`models.net.loss`. After every epoch the checkpoint is rewritten atomically with
the finished members and a ``resume`` record (member, epoch, optimiser and scheduler
state), so ``--resume`` continues where a run stopped. Finally one scalar
``cov_scale`` for the combined ensemble's covariances is fitted on the dev set so that
its 90% ellipses hold 90% of the dev points (:func:`calibrate_scale`); the
predictor applies it.

Under ``torchrun`` (``WORLD_SIZE`` > 1) the members are trained with
DistributedDataParallel over the gloo backend: every rank takes its share of each
epoch's batches, rank 0 alone evaluates, logs and writes checkpoints.
"""

from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from data.dataset import Dataset
from data.errors import DataError
from models.checkpoint import read_checkpoint, save_checkpoint
from models.net import NetConfig, TrajectoryNet, agent_frame, local_future, loss
from models.predictor import EnsemblePredictor

from .evaluate import score
from .windows import WindowSet


@dataclass(frozen=True)
class TrainConfig:
    members: int = 5
    epochs: int = 10
    batch_size: int = 512
    lr: float = 2e-3
    stride: int = 3
    seed: int = 0
    dev_fraction: float = 0.1
    max_windows: int = 0  # 0: all; else a seeded random subset (for quick runs)

    def __post_init__(self) -> None:
        if self.members < 1 or self.epochs < 1 or self.batch_size < 2 or self.stride < 1:
            raise ValueError("TrainConfig: members, epochs >= 1, batch_size >= 2, stride >= 1")
        if not (self.lr > 0 and 0 <= self.dev_fraction < 1 and self.max_windows >= 0):
            raise ValueError("TrainConfig: lr > 0, 0 <= dev_fraction < 1, max_windows >= 0")


def split_train_dev(ds: Dataset, scenarios: list[str], dev_fraction: float):
    """``({scenario: train files}, {scenario: dev files})`` from the official train split."""
    train, dev = {}, {}
    for s in scenarios:
        files = ds.split_files(s, "train")
        n_dev = max(1, math.ceil(dev_fraction * len(files))) if dev_fraction > 0 else 0
        if len(files) - n_dev < 1:
            n_dev = 0
        train[s], dev[s] = files[:len(files) - n_dev], files[len(files) - n_dev:]
    return train, {s: f for s, f in dev.items() if f}


def _world() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _batch(ws: WindowSet, idx: np.ndarray) -> dict:
    return {k: torch.from_numpy(ws.samples[k][idx]) for k in
            ("origin", "heading", "hist", "hist_mask", "nbr", "nbr_mask", "lanes", "fut")}


def dev_metrics(net: TrajectoryNet, cfg: NetConfig, dev: WindowSet) -> dict:
    pred = EnsemblePredictor(cfg, [net.eval()])
    modes, probs, covs = pred.predict_arrays(dev.samples, torch.from_numpy(dev.chunks))
    net.train()
    return score(modes, probs, covs, dev.samples)


class _Log:
    FIELDS = ("member", "epoch", "train_loss", "minADE", "minFDE", "MR", "NLL", "cov90",
              "lr", "epoch_s")

    def __init__(self, path: Path | None, tensorboard_dir: Path | None) -> None:
        self.path = path
        self.tb = None
        if tensorboard_dir is not None:
            try:
                from torch.utils.tensorboard import SummaryWriter  # optional dependency
            except ImportError:
                raise DataError("--tensorboard needs the tensorboard package: "
                                "pip install 'phmcts[tensorboard]'") from None
            self.tb = SummaryWriter(str(tensorboard_dir))

    def write(self, row: dict) -> None:
        if self.path is not None:
            new = not self.path.exists()
            with open(self.path, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=self.FIELDS)
                if new:
                    w.writeheader()
                w.writerow({k: row.get(k, "") for k in self.FIELDS})
        if self.tb is not None:
            step = row["member"] * 1000 + row["epoch"]
            for k in ("train_loss", "minADE", "minFDE", "MR", "NLL", "cov90"):
                if row.get(k) != "":
                    self.tb.add_scalar(f"member{row['member']}/{k}", row[k], step)


def _epoch_order(n: int, seed: int, epoch: int, batch: int, rank: int, world: int):
    perm = np.random.default_rng([seed, epoch]).permutation(n)
    n_batches = n // (batch * world)
    return [perm[(i * world + rank) * batch:(i * world + rank + 1) * batch]
            for i in range(max(1, n_batches))]


def train_ensemble(train: WindowSet, dev: WindowSet | None, net_cfg: NetConfig,
                   cfg: TrainConfig, out: Path, meta: dict, resume: bool = False,
                   log_csv: Path | None = None, tensorboard_dir: Path | None = None,
                   progress: bool = True) -> dict:
    """Trains ``cfg.members`` members; returns the final checkpoint's metadata."""
    rank, world = _world()
    members, done_meta, start = [], [], {"member": 0, "epoch": 0}
    prior_wall = 0.0
    if resume and out.is_file():
        doc = read_checkpoint(out)
        members = list(doc["members"])
        done_meta = list(doc["meta"].get("member_metrics", []))
        prior_wall = float(doc["meta"].get("train_wall_s", 0.0))
        start = doc.get("resume", {"member": len(members), "epoch": 0})
    log = _Log(log_csv if rank == 0 else None, tensorboard_dir if rank == 0 else None)
    chunks = torch.from_numpy(train.chunks)
    t_all = time.perf_counter() - prior_wall
    for m in range(int(start["member"]), cfg.members):
        torch.manual_seed(cfg.seed + m)
        net = TrajectoryNet(net_cfg)
        model = torch.nn.parallel.DistributedDataParallel(net) if world > 1 else net
        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
        steps = cfg.epochs * len(_epoch_order(len(train), 0, 0, cfg.batch_size, 0, world))
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps)
        first_epoch = 0
        if m == int(start["member"]) and "model" in start:
            net.load_state_dict(start["model"])
            opt.load_state_dict(start["optim"])
            sched.load_state_dict(start["sched"])
            first_epoch = int(start["epoch"])
        for epoch in range(first_epoch, cfg.epochs):
            t0 = time.perf_counter()
            order = _epoch_order(len(train), cfg.seed + m, epoch, cfg.batch_size, rank, world)
            total = 0.0
            bar = tqdm(order, desc=f"member {m + 1}/{cfg.members} epoch {epoch + 1}/"
                       f"{cfg.epochs}", unit="batch", leave=False,
                       disable=(not progress or rank != 0) or None)
            for idx in bar:
                b = _batch(train, idx)
                mu, sigma, rho, logits = model(agent_frame(b, chunks))
                value = loss(mu, sigma, rho, logits,
                             local_future(b["fut"], b["origin"], b["heading"]))
                opt.zero_grad(set_to_none=True)
                value.backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
                opt.step()
                sched.step()
                total += float(value.detach())
            row = {"member": m, "epoch": epoch + 1, "train_loss": total / len(order),
                   "lr": sched.get_last_lr()[0], "epoch_s": time.perf_counter() - t0}
            if rank == 0:
                if dev is not None and len(dev):
                    s = dev_metrics(net, net_cfg, dev)
                    k = net_cfg.modes
                    row |= {"minADE": s[f"minADE{k}"], "minFDE": s[f"minFDE{k}"],
                            "MR": s[f"MR{k}"], "NLL": s["NLL"], "cov90": s["coverage"]["0.9"]}
                log.write(row)
                last = epoch + 1 == cfg.epochs
                state = {k: v.detach().clone() for k, v in net.state_dict().items()}
                if last:
                    members.append(state)
                    done_meta.append({k: row.get(k) for k in ("member", "minADE", "minFDE",
                                                              "MR", "NLL", "cov90")})
                res = None if last else {"member": m, "epoch": epoch + 1, "model": state,
                                         "optim": opt.state_dict(), "sched": sched.state_dict()}
                if last and m + 1 < cfg.members:
                    res = {"member": m + 1, "epoch": 0}
                meta_now = meta | {"train_config": asdict(cfg), "member_metrics": done_meta,
                                   "train_wall_s": round(time.perf_counter() - t_all, 1)}
                save_checkpoint(out, net_cfg, members, meta_now, res)
            if world > 1:
                dist.barrier()
    final = meta | {"train_config": asdict(cfg), "member_metrics": done_meta,
                    "train_wall_s": round(time.perf_counter() - t_all, 1)}
    if rank == 0 and dev is not None and len(dev) and len(members) == cfg.members:
        final["cov_scale"] = calibrate_scale(net_cfg, members, dev)
        save_checkpoint(out, net_cfg, members, final)
    return final


def calibrate_scale(net_cfg: NetConfig, members: list[dict], dev: WindowSet,
                    level: float = 0.9) -> float:
    """Covariance scale s making the ensemble's ``level`` coverage exact on the dev set.

    Coverage of the minADE mode's ellipse is monotone in a common scale of the
    covariances, so s is the ``level`` quantile of the dev points' squared Mahalanobis
    distances over the chi-square(2) ``level`` quantile.
    """
    from data.metrics import mahalanobis2, min_ade_fde
    nets = []
    for state in members:
        net = TrajectoryNet(net_cfg)
        net.load_state_dict(state)
        nets.append(net.eval())
    modes, _, covs = EnsemblePredictor(net_cfg, nets).predict_arrays(
        dev.samples, torch.from_numpy(dev.chunks))
    gt = dev.samples["fut"].astype(np.float64)
    _, _, best = min_ade_fde(modes, gt)
    rows = np.arange(len(gt))
    m2, _ = mahalanobis2(gt - modes[rows, best], covs[rows, best])
    return float(np.quantile(m2, level) / (-2.0 * np.log(1.0 - level)))


def maybe_init_distributed() -> bool:
    """Initialises gloo when launched by torchrun; returns whether distributed."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        dist.init_process_group("gloo")
        return True
    return dist.is_available() and dist.is_initialized()
