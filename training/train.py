"""Training a deep ensemble of :class:`models.net.TrajectoryNet`.

Data: windows (1 s history + 3 s future) every ``stride`` frames of the official
*training* files of the chosen scenarios; the official validation files never enter.
The last ``dev_fraction`` of each scenario's training files (at least one) is held out
as the *dev* set whose metrics are logged every epoch; it is not used for fitting or for
choosing anything (the last epoch's weights are kept).

Each member m is trained by :func:`training.members.train_member` (seed ``seed + m``),
``jobs`` members at a time (``train --jobs``: worker processes, the threads shared
among them; on a CPU the small network uses two processes of one thread better than one
of two). Each member's progress is written after every epoch to its own part file, and
the checkpoint is rewritten atomically after every finished member, so ``--resume``
continues where a run stopped. Finally the combined
ensemble's covariances are calibrated on the dev set (:func:`calibrate`,
:mod:`models.calibration`: the members' own variances scaled per speed band and horizon
step so that the 90% ellipses hold 90% of the dev points, their spread kept); the
predictor applies it.

Under ``torchrun`` (``WORLD_SIZE`` > 1) the members are trained with
DistributedDataParallel over the gloo backend: every rank takes its share of each
epoch's batches, rank 0 alone evaluates, logs and writes checkpoints.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from data.dataset import Dataset
from data.errors import DataError
from models.calibration import CovCalibration, current_speed
from models.calibration import fit as fit_calibration
from models.checkpoint import read_checkpoint, save_checkpoint
from models.ensemble import combine_parts
from models.net import NetConfig, TrajectoryNet
from models.predictor import EnsemblePredictor

from .members import WindowSpec, member_worker, part_path, replay_log_rows, train_member, \
    world
from .windows import WindowSet


@dataclass(frozen=True)
class TrainConfig:
    members: int = 4
    epochs: int = 14
    batch_size: int = 512
    lr: float = 2e-3
    stride: int = 3
    seed: int = 0
    dev_fraction: float = 0.1
    max_windows: int = 0  # 0: all; else a seeded random subset (for quick runs)
    fde_weight: float = 0.0  # the winner minimises ADE + fde_weight x FDE
    reflect: float = 0.0  # share of each batch mirrored (training.augment.reflect)
    init: str = ""  # fine-tuning: the ensemble whose member m starts member m ("": none)

    def __post_init__(self) -> None:
        if self.members < 1 or self.epochs < 1 or self.batch_size < 2 or self.stride < 1:
            raise ValueError("TrainConfig: members, epochs >= 1, batch_size >= 2, stride >= 1")
        if not (self.lr > 0 and 0 <= self.dev_fraction < 1 and self.max_windows >= 0):
            raise ValueError("TrainConfig: lr > 0, 0 <= dev_fraction < 1, max_windows >= 0")
        if not (self.fde_weight >= 0 and 0 <= self.reflect <= 1):
            raise ValueError("TrainConfig: fde_weight >= 0, 0 <= reflect <= 1")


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


def train_ensemble(train: WindowSet, dev: WindowSet | None, net_cfg: NetConfig,
                   cfg: TrainConfig, out: Path, meta: dict, resume: bool = False,
                   log_csv: Path | None = None, *, tensorboard_dir: Path | None = None,
                   progress: bool = True, jobs: int = 1, spec: WindowSpec | None = None,
                   threads: int = 1, device: str = "cpu") -> dict:
    """Trains ``cfg.members`` members, ``jobs`` at a time (``jobs`` > 1: worker
    processes of ``threads // jobs`` threads each, rebuilding the windows from ``spec``);
    returns the final checkpoint's metadata.

    ``out`` is rewritten after every finished member (members in index order, each one's
    last dev metrics in ``member_metrics``); with ``resume`` the members already in it
    are kept and the others continue from their part files."""
    rank, wsize = world()
    meta = meta | _kept_calibration(cfg, dev)
    done, prior_wall = _resumed(out, net_cfg, cfg) if resume else ({}, 0.0)
    if not resume and rank == 0:  # a fresh run never continues an old run's members
        for m in range(cfg.members):
            part_path(out, m).unlink(missing_ok=True)
    if wsize > 1:
        dist.barrier()  # (no rank reads a part file before rank 0 has removed it)
    tb = _tensorboard(tensorboard_dir) if rank == 0 else None
    log = log_csv if rank == 0 else None
    t_all = time.perf_counter() - prior_wall

    def finish(m: int, state: dict, row: dict) -> None:
        done[m] = (state, {k: row.get(k) for k in ("member", "minADE", "minFDE", "MR",
                                                    "NLL", "cov90")})
        if rank == 0:
            save_checkpoint(out, net_cfg, [done[i][0] for i in sorted(done)],
                            _meta(meta, cfg, done, t_all))
            part_path(out, m).unlink(missing_ok=True)

    todo = [m for m in range(cfg.members) if m not in done]
    if jobs > 1 and len(todo) > 1:
        for m, state, row in _in_workers(todo, spec, net_cfg, cfg, out, log, jobs=jobs,
                                         threads=threads, device=device):
            finish(m, state, row)
            replay_log_rows(log, m, tb)  # the worker wrote the CSV; TensorBoard here
    else:
        for m in todo:
            finish(m, *train_member(train, dev, net_cfg, cfg, m, out, log, tb=tb,
                                    progress=progress, device=device))
    final = _meta(meta, cfg, done, t_all)
    if rank == 0 and dev is not None and len(dev) and len(done) == cfg.members:
        cal, scale = calibrate(net_cfg, [done[i][0] for i in sorted(done)], dev)
        final |= {"cov_calibration": cal.to_meta(), "cov_scale": scale}
        final["train_wall_s"] = round(time.perf_counter() - t_all, 1)
        save_checkpoint(out, net_cfg, [done[i][0] for i in sorted(done)], final)
    return final


def _kept_calibration(cfg: TrainConfig, dev: WindowSet | None) -> dict:
    """Fine-tuning without dev windows (``cfg.init``; a few recordings spare none): the
    init ensemble's covariance calibration, which nothing here can fit anew; else none
    (with dev windows :func:`calibrate` fits one)."""
    if not cfg.init or (dev is not None and len(dev)):
        return {}
    kept = read_checkpoint(cfg.init)["meta"]
    return {k: kept[k] for k in ("cov_calibration", "cov_scale") if k in kept}


def _in_workers(todo: list[int], spec: WindowSpec, net_cfg: NetConfig, cfg: TrainConfig,
                out: Path, log: Path | None, *, jobs: int, threads: int, device: str):
    """Yields ``(member, state, row)`` as ``jobs`` spawned processes of ``threads // jobs``
    threads each train the members ``todo`` (in their order)."""
    if world()[1] > 1 or spec is None:
        raise ValueError("train --jobs > 1 needs one process (not torchrun) and a window spec")
    per = max(1, threads // jobs)
    with mp.get_context("spawn").Pool(min(jobs, len(todo))) as pool:
        handles = [pool.apply_async(member_worker, (spec, net_cfg, cfg, m, str(out),
                                                    str(log) if log else None),
                                    {"threads": per, "slot": i % jobs, "device": device})
                   for i, m in enumerate(todo)]
        for h in handles:
            yield h.get()
        pool.close()  # let the workers exit (the with-block alone terminates them)
        pool.join()


def check_resume(out: Path, net_cfg: NetConfig, cfg: TrainConfig) -> dict | None:
    """The checkpoint in ``out`` that ``--resume`` continues (None: none yet), after
    checking that it was trained with this network and training config (``members``
    may grow, not shrink) and that every member fits the network (else :class:`DataError`, one line)."""
    if not out.is_file():
        return None
    doc = read_checkpoint(out)
    if doc["config"] != net_cfg.to_dict():
        old = doc["net_config"]
        diff = [f"{f.name} {getattr(old, f.name)!r} (asked {getattr(net_cfg, f.name)!r})"
                for f in fields(NetConfig) if getattr(old, f.name) != getattr(net_cfg, f.name)]
        raise DataError(f"--resume: {out} was trained with another network: "
                        f"{', '.join(diff)}; pass the same switches or another --out")
    old = doc["meta"].get("train_config", {})
    diff = [f"{k} {old.get(k)!r} (asked {v!r})" for k, v in asdict(cfg).items()
            if k in old and old[k] != v and k != "members"]  # (more members: it grows)
    if diff:
        raise DataError(f"--resume: {out} was trained with {', '.join(diff)}; pass the "
                        "same switches or another --out")
    if len(doc["members"]) > cfg.members:
        raise DataError(f"--resume: {out} holds {len(doc['members'])} members, "
                        f"--members asks {cfg.members}")
    for i, state in enumerate(doc["members"]):
        try:
            TrajectoryNet(net_cfg).load_state_dict(state)
        except (RuntimeError, KeyError, TypeError) as e:
            raise DataError(f"--resume: {out} member {i} does not fit the network "
                            f"({str(e).splitlines()[0]})") from None
    return doc


def _resumed(out: Path, net_cfg: NetConfig, cfg: TrainConfig,
             ) -> tuple[dict[int, tuple[dict, dict]], float]:
    """``({member: (state, metrics row)}, wall seconds spent)`` of the members an earlier
    run finished into ``out`` (none when it does not exist yet; checked by
    :func:`check_resume`)."""
    doc = check_resume(out, net_cfg, cfg)
    if doc is None:
        return {}, 0.0
    rows = list(doc["meta"].get("member_metrics", []))
    done = {}
    for i, state in enumerate(doc["members"]):
        row = rows[i] if i < len(rows) else {}
        done[int(row.get("member", i))] = (state, row)
    return done, float(doc["meta"].get("train_wall_s", 0.0))


def _meta(meta: dict, cfg: TrainConfig, done: dict, t_all: float) -> dict:
    return meta | {"train_config": asdict(cfg),
                   "member_metrics": [done[i][1] for i in sorted(done)],
                   "train_wall_s": round(time.perf_counter() - t_all, 1)}


def _tensorboard(folder: Path | None):
    if folder is None:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter  # optional dependency
    except ImportError:
        raise DataError("--tensorboard needs the tensorboard package: "
                        "pip install 'phmcts[tensorboard]'") from None
    return SummaryWriter(str(folder))


def calibrate(net_cfg: NetConfig, members: list[dict], dev: WindowSet,
              level: float = 0.9) -> tuple[CovCalibration, float]:
    """The ensemble's covariance calibration (:mod:`models.calibration`) on the dev set:
    the minADE mode's aleatoric part scaled per speed band and step to ``level``
    coverage, the members' spread kept; and, for the ablation (``evaluate --calibration
    scalar``), the previous rule: one scale of the whole covariance with ``level``
    coverage over all steps."""
    from data.metrics import mahalanobis2, min_ade_fde
    nets = []
    for state in members:
        net = TrajectoryNet(net_cfg)
        net.load_state_dict(state)
        nets.append(net.eval())
    raw = EnsemblePredictor(net_cfg, nets).members_raw(dev.samples,
                                                       torch.from_numpy(dev.chunks))
    modes, _, aleatoric, epistemic = combine_parts(*raw)
    gt = dev.samples["fut"].astype(np.float64)
    _, _, best = min_ade_fde(modes, gt)
    rows = np.arange(len(gt))
    diff, a, e = gt - modes[rows, best], aleatoric[rows, best], epistemic[rows, best]
    cal = fit_calibration(diff, a, e, current_speed(dev.samples), level)
    m2, _ = mahalanobis2(diff, a + e)
    return cal, float(np.quantile(m2, level) / (-2.0 * np.log(1.0 - level)))


def maybe_init_distributed() -> bool:
    """Initialises gloo when launched by torchrun; returns whether distributed."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        dist.init_process_group("gloo")
        return True
    return dist.is_available() and dist.is_initialized()
