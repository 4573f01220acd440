"""One ensemble member's training loop, resumable, runnable in a worker process.

Member ``m`` is trained with seed ``cfg.seed + m`` (initialisation, batch order and
augmentation; with ``cfg.init``, an ensemble checkpoint, it starts from that ensemble's
member ``m`` instead of a random draw): Adam, cosine learning-rate decay over all its
steps, the winner-takes-all loss of :func:`models.net.loss`, reflection
(:mod:`training.augment`). After every epoch its progress is written atomically to its
own *part* file (the weights, optimiser and scheduler state), so a stopped run resumes
at the member's next epoch; the last epoch's weights are kept.

:class:`WindowSpec` names the windows instead of holding them, so that a worker process
(``train --jobs J``) rebuilds them from the feature cache rather than receiving them
through a pipe.
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from data.errors import DataError
from models.checkpoint import read_checkpoint, save_checkpoint
from models.net import NetConfig, TrajectoryNet, agent_frame, local_future, loss
from models.predictor import EnsemblePredictor

from .augment import reflect
from .evaluate import score
from .windows import WindowSet, build_windows

LOG_FIELDS = ("member", "epoch", "train_loss", "minADE", "minFDE", "MR", "NLL", "cov90",
              "lr", "epoch_s")


@dataclass(frozen=True)
class WindowSpec:
    """How to build the training and dev windows (from the cache, in any process)."""

    data_root: str
    train_files: dict
    dev_files: dict
    features: object  # models.features.FeatureConfig
    stride: int
    cache_dir: str
    max_windows: int = 0
    seed: int = 0

    def build(self, progress: bool = False) -> tuple[WindowSet, WindowSet | None]:
        cache = Path(self.cache_dir)
        train = build_windows(self.data_root, self.train_files, self.features, self.stride,
                              cache, progress=progress)
        if self.max_windows and self.max_windows < len(train):
            pick = np.random.default_rng(self.seed).choice(len(train), self.max_windows,
                                                           False)
            train = train.subset(np.sort(pick))
        dev = (build_windows(self.data_root, self.dev_files, self.features, 10, cache,
                             progress=progress) if self.dev_files else None)
        return train, dev


def world() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def batch_of(ws: WindowSet, idx: np.ndarray) -> dict:
    return {k: torch.from_numpy(ws.samples[k][idx]) for k in
            ("origin", "heading", "hist", "hist_mask", "nbr", "nbr_mask", "lanes", "fut")}


def dev_metrics(net: TrajectoryNet, cfg: NetConfig, dev: WindowSet) -> dict:
    """The member's dev metrics (evaluated on the CPU; the net is moved back after)."""
    device = next(net.parameters()).device
    pred = EnsemblePredictor(cfg, [net.cpu().eval()])
    modes, probs, covs = pred.predict_arrays(dev.samples, torch.from_numpy(dev.chunks))
    net.to(device).train()
    return score(modes, probs, covs, dev.samples)


def epoch_order(n: int, seed: int, epoch: int, batch: int, rank: int, wsize: int):
    perm = np.random.default_rng([seed, epoch]).permutation(n)
    n_batches = n // (batch * wsize)
    return [perm[(i * wsize + rank) * batch:(i * wsize + rank + 1) * batch]
            for i in range(max(1, n_batches))]


def write_log_row(path: Path | None, row: dict, tb=None) -> None:
    """Appends one row to the CSV log (one short write, safe from several processes)."""
    if path is not None:
        new = not path.exists()
        path.parent.mkdir(parents=True, exist_ok=True)  # `--out "new dir/t.pt"` (issue 45)
        with open(path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
            if new:
                w.writeheader()
            w.writerow({k: row.get(k, "") for k in LOG_FIELDS})
    if tb is not None:
        step = row["member"] * 1000 + row["epoch"]
        for k in ("train_loss", "minADE", "minFDE", "MR", "NLL", "cov90"):
            if row.get(k) != "":
                tb.add_scalar(f"member{row['member']}/{k}", row[k], step)


def replay_log_rows(path: Path | None, m: int, tb) -> None:
    """Sends member ``m``'s rows of the CSV log to TensorBoard (``tb``; a worker process
    of ``--jobs`` writes only the CSV)."""
    if tb is None or path is None or not path.is_file():
        return
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row["member"] == str(m):
                write_log_row(None, {k: (float(v) if v not in ("", None) else "")
                                     for k, v in row.items()} | {"member": m,
                                                                 "epoch": int(row["epoch"])},
                              tb)


def part_path(out: Path, m: int) -> Path:
    return out.with_name(f".{out.stem}.member{m}.part.pt")


def _cpu_state(net: TrajectoryNet) -> dict:
    return {k: v.detach().to("cpu", copy=True) for k, v in net.state_dict().items()}


def train_member(train: WindowSet, dev: WindowSet | None, net_cfg: NetConfig, cfg, m: int,
                 out: Path, log: Path | None, *, tb=None, progress: bool = True,
                 position: int = 0, device: str = "cpu") -> tuple[dict, dict]:
    """Trains member ``m`` on ``device`` (resuming from its part file); returns
    ``(state_dict, row)`` with ``row`` its last epoch's log row."""
    rank, wsize = world()
    net = _member_net(net_cfg, cfg, m)
    model = torch.nn.parallel.DistributedDataParallel(net) if wsize > 1 else net
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    steps = cfg.epochs * len(epoch_order(len(train), 0, 0, cfg.batch_size, 0, wsize))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps)
    part = part_path(out, m)
    first, row = _resume_member(part, net_cfg, net, opt, sched)
    net.to(device)  # (in place: the optimiser keeps its parameters)
    _optimiser_to(opt, device)
    chunks = torch.from_numpy(train.chunks).to(device)
    for epoch in range(first, cfg.epochs):
        t0 = time.perf_counter()
        order = epoch_order(len(train), cfg.seed + m, epoch, cfg.batch_size, rank, wsize)
        gen = torch.Generator().manual_seed((cfg.seed + m) * 100_003 + epoch)
        total = 0.0
        bar = tqdm(order, desc=f"member {m + 1}/{cfg.members} epoch {epoch + 1}/"
                   f"{cfg.epochs}", unit="batch", leave=False, position=position,
                   disable=(not progress or rank != 0) or None)
        for idx in bar:
            b = {k: v.to(device, non_blocking=True) for k, v in batch_of(train, idx).items()}
            x, fut = reflect(agent_frame(b, chunks),
                             local_future(b["fut"], b["origin"], b["heading"]),
                             cfg.reflect, gen)
            mu, sigma, rho, logits = model(x)
            value = loss(mu, sigma, rho, logits, fut, fde_weight=cfg.fde_weight)
            opt.zero_grad(set_to_none=True)
            value.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
            opt.step()
            sched.step()
            total += float(value.detach())
        row = {"member": m, "epoch": epoch + 1, "train_loss": total / len(order),
               "lr": sched.get_last_lr()[0], "epoch_s": time.perf_counter() - t0}
        if rank == 0:
            row |= _dev_row(net, net_cfg, dev)
            write_log_row(log, row, tb)
            state = _cpu_state(net)
            save_checkpoint(part, net_cfg, [], {"member": m}, {
                "member": m, "epoch": epoch + 1, "model": state, "optim": opt.state_dict(),
                "sched": sched.state_dict(), "row": row})
        if wsize > 1:
            dist.barrier()
    return _cpu_state(net), row


def _member_net(net_cfg: NetConfig, cfg, m: int) -> TrajectoryNet:
    """Member ``m``'s network before its first epoch: drawn with seed ``cfg.seed + m``,
    or, fine-tuning (``cfg.init``), member ``m`` of that ensemble."""
    torch.manual_seed(cfg.seed + m)
    net = TrajectoryNet(net_cfg)
    if cfg.init:
        net.load_state_dict(read_checkpoint(cfg.init)["members"][m])
    return net


def _resume_member(part: Path, net_cfg: NetConfig, net, opt, sched) -> tuple[int, dict]:
    """``(first epoch, last row)``: the member's part file loaded into ``net``, ``opt``
    and ``sched`` where an earlier run left one (else ``(0, {})``)."""
    if not part.is_file():
        return 0, {}
    whole = read_checkpoint(part)
    if whole["config"] != net_cfg.to_dict():
        raise DataError(f"{part} was written for another network config: remove it or "
                        "train with the same options")
    doc = whole["resume"]
    net.load_state_dict(doc["model"])
    opt.load_state_dict(doc["optim"])
    sched.load_state_dict(doc["sched"])
    return int(doc["epoch"]), dict(doc.get("row", {}))


def _dev_row(net, net_cfg: NetConfig, dev: WindowSet | None) -> dict:
    """The epoch's dev metrics for the log row (none without dev windows)."""
    if dev is None or not len(dev):
        return {}
    s = dev_metrics(net, net_cfg, dev)
    k = net_cfg.modes
    return {"minADE": s[f"minADE{k}"], "minFDE": s[f"minFDE{k}"], "MR": s[f"MR{k}"],
            "NLL": s["NLL"], "cov90": s["coverage"]["0.9"]}


def _optimiser_to(opt: torch.optim.Optimizer, device: str) -> None:
    for st in opt.state.values():
        for k, v in st.items():
            if isinstance(v, torch.Tensor) and k != "step":
                st[k] = v.to(device)


def member_worker(spec: WindowSpec, net_cfg: NetConfig, cfg, m: int, out: str,
                  log: str | None, *, threads: int, slot: int,
                  device: str = "cpu") -> tuple[int, dict, dict]:
    """Entry point of a ``--jobs`` worker process: member ``m`` on ``threads`` threads."""
    torch.set_num_threads(threads)
    train, dev = spec.build()
    state, row = train_member(train, dev, net_cfg, cfg, m, Path(out),
                              Path(log) if log else None, progress=True, position=slot,
                              device=device)
    return m, state, row
