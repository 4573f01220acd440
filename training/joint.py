"""Training the learned joint predictor (:mod:`models.joint_net`) on cases of the
training files (issue 47).

Cases are :func:`data.cases.cut_cases`' with a shorter stride than evaluation's (10
frames: windows overlap, four times the cases), their agents' marginals the frozen
shipped ensemble's at each case's present, computed once (:func:`file_items`); the head
is then fitted by Adam on the joint winner-takes-all loss for a fixed number of epochs
(no early stopping on any evaluation data: a dev share of the training cases, every
tenth training file's, is reported only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from data.cases import CaseConfig, cut_cases
from data.joint_select import Marginals, cover_choices
from models.joint_net import SCALE, JointConfig, JointNet, to_frame, case_inputs, joint_loss


@dataclass(frozen=True)
class JointTrainConfig:
    epochs: int = 30
    batch: int = 32
    lr: float = 5e-4
    stride: int = 10
    seed: int = 0
    fde_weight: float = 0.0  # the winner by ADE + w FDE
    weight_decay: float = 0.0  # AdamW's
    final_weight: float = 0.0  # the winner's regression: ADE + w FDE

    def __post_init__(self) -> None:
        if not (self.epochs >= 1 and self.batch >= 1 and self.lr > 0 and self.stride >= 1
                and min(self.fde_weight, self.weight_decay, self.final_weight) >= 0):
            raise ValueError("JointTrainConfig: epochs, batch, stride >= 1, lr > 0, "
                             "fde_weight, weight_decay and final_weight >= 0")


def file_items(tracks, file: int, predictor, stride: int, readings=None) -> list[dict]:
    """Every case of one file (``stride`` frames apart) as the network's inputs (the
    ensemble's encodings ``ctx`` among them, and what ``readings(case, marginals)``
    gives, if given: ``{"game": [N, G], "pairs": [N, N, 6, 6]}``, either) and its agents'
    recorded futures (agent frame, scaled): one batch of the ensemble a file."""
    from models.features import frame_index, samples_at
    cases = cut_cases(tracks, file, CaseConfig(stride=stride))
    if not cases:
        return []
    ix = frame_index(tracks)
    parts = [samples_at(tracks, list(c.track_ids), c.frame, predictor.bank,
                        predictor.cfg.features, c.case_id, ix) for c in cases]
    samples = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    modes, probs, _, context = predictor.predict_with_context(samples)
    out, a = [], 0
    for c in cases:
        m = Marginals(modes[a:a + c.n, :, :30], probs[a:a + c.n], context[a:a + c.n])
        anchor = cover_choices(m, c.scored, np.random.default_rng([0, c.file, c.frame]))
        x = case_inputs(c, m.modes, m.probs, anchor, m.context,
                        **({} if readings is None else readings(c, m)))
        x["gt"] = (to_frame(c.future, x["origin"], x["heading"]) * SCALE).astype(np.float32)
        out.append(x)
        a += c.n
    return out


def collate(items: list[dict]):
    """Padded tensors ``feat [B, N, F]``, ``marg [B, N, 6, 30, 2]``, ``gt [B, N, 30, 2]``,
    ``mask [B, N]``, ``anchor [B, J, N]``, ``ctx [B, N, E]``, ``game [B, N, G]`` and
    ``pairs [B, N, N, 6, 6]`` (each None if the items have none; N the batch's largest
    case)."""
    n = max(len(x["feat"]) for x in items)

    def pad(key, axes=1):
        a = items[0][key]
        out = np.zeros((len(items),) + (n,) * axes + a.shape[axes:], np.float32)
        for i, x in enumerate(items):
            out[(i,) + (slice(0, len(x[key])),) * axes] = x[key]
        return torch.from_numpy(out)
    mask = torch.zeros(len(items), n, dtype=torch.bool)
    for i, x in enumerate(items):
        mask[i, :len(x["feat"])] = True
    anchor = torch.zeros(len(items), items[0]["anchor"].shape[1], n, dtype=torch.long)
    for i, x in enumerate(items):
        anchor[i, :, :len(x["anchor"])] = torch.from_numpy(x["anchor"].T.copy())
    extra = tuple(pad(k, 1 + (k == "pairs")) if k in items[0] else None
                  for k in ("ctx", "game", "pairs"))
    return (pad("feat"), pad("marg"), pad("gt"), mask, anchor) + extra


def fit(train: list[dict], dev: list[dict], cfg: JointConfig, tc: JointTrainConfig,
        progress=None, init: JointNet | None = None) -> tuple[JointNet, list[dict]]:
    """The trained head and its per-epoch ``{epoch, train_loss, dev_minJointFDE}``: a new
    head of ``cfg``, or ``init`` (a trained head, its own config; fine-tuned in place)
    trained further on ``train``."""
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    if init is not None and init.cfg != cfg:
        raise ValueError("fit: init's config is not cfg")
    net = JointNet(cfg) if init is None else init
    opt = torch.optim.AdamW(net.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, tc.epochs)
    history = []
    for epoch in range(tc.epochs):
        net.train()
        order, losses = rng.permutation(len(train)), []
        for a in range(0, len(order), tc.batch):
            feat, marg, gt, mask, anchor, *extra = collate([train[i]
                                                            for i in order[a:a + tc.batch]])
            traj, logits, pick = net(feat, marg, mask, anchor, *extra)
            loss, _ = joint_loss(traj, logits, gt, mask, pick, marg, tc.fde_weight,
                                 tc.final_weight)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            losses.append(float(loss.detach()))
        sched.step()
        history.append({"epoch": epoch + 1, "train_loss": float(np.mean(losses)),
                        "dev_minJointFDE": dev_fde(net, dev)})
        if progress is not None:
            progress(history[-1])
    net.eval()
    return net, history


@torch.inference_mode()
def dev_fde(net: JointNet, dev: list[dict], batch: int = 64) -> float | None:
    """The mean over dev cases of minJointFDE over all their agents (m; None without dev
    cases)."""
    if not dev:
        return None
    net.eval()
    out = []
    for a in range(0, len(dev), batch):
        feat, marg, gt, mask, anchor, *extra = collate(dev[a:a + batch])
        traj, *_ = net(feat, marg, mask, anchor, *extra)
        fde = (traj[..., -1, :] - gt[:, None, :, -1]).norm(dim=-1) / SCALE  # [B, J, N]
        m = mask[:, None].float()
        out += ((fde * m).sum(-1) / m.sum(-1)).min(1).values.tolist()
    return float(np.mean(out))


def n_parameters(net: JointNet) -> int:
    return int(sum(p.numel() for p in net.parameters()))

