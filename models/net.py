"""The trajectory network: a small agent-centric encoder with attention over neighbours
and lanes, decoding K modes of F steps with per-step bivariate Gaussians.

Inputs are the sample dicts of :mod:`models.features` as tensors plus the lane bank's
chunks; :func:`agent_frame` rotates and translates everything into the target's frame
(x forward). Positions are scaled by 1/10 (so typical values are O(1)) on the way in.

Architecture (``d`` = ``hidden``): target history MLP -> d; each neighbour's history MLP
-> d; each lane piece: its P ordered points (x, y, dx, dy, valid) flattened through one
MLP -> d (``lane_encoder="flat"``, the default; 2.2x faster to train than the PointNet
of the first checkpoints, ``"pointnet"``: per-point MLP then max-pool; ``use_map=False``
masks the lane tokens out, the map ablation); the target token attends (``heads``
heads) to neighbour and lane tokens; ``K`` learned mode queries added to the fused
context, each through an MLP to ``F x 5`` (mean x, y, log sigma x, log sigma y,
correlation) and a logit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from .features import FeatureConfig

SCALE = 0.1
MIN_SIGMA = 0.03  # m
MAX_RHO = 0.95
LANE_ENCODERS = ("flat", "pointnet")


MAX_HIDDEN = 4096  # ~330 M parameters (they grow as hidden^2): past what this machine trains
MAX_MODES = 64


@dataclass(frozen=True)
class NetConfig:
    modes: int = 6
    hidden: int = 96
    heads: int = 4
    cumulative: bool = True
    features: FeatureConfig = FeatureConfig()
    lane_encoder: str = "flat"
    use_map: bool = True  # False: the lane tokens are masked out (the map ablation)

    def __post_init__(self) -> None:
        for k in ("modes", "hidden", "heads"):
            v = getattr(self, k)
            if not isinstance(v, int) or isinstance(v, bool):
                raise ValueError(f"NetConfig.{k}: a whole number, got {v!r}")
        if not (1 <= self.modes <= MAX_MODES and 8 <= self.hidden <= MAX_HIDDEN
                and self.heads >= 1 and self.hidden % self.heads == 0):
            raise ValueError(f"NetConfig: modes in [1, {MAX_MODES}], hidden in [8, "
                             f"{MAX_HIDDEN}] and divisible by heads, got modes "
                             f"{self.modes}, hidden {self.hidden}, heads {self.heads}")
        if self.lane_encoder not in LANE_ENCODERS:
            raise ValueError(f"NetConfig.lane_encoder: one of {', '.join(LANE_ENCODERS)}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "NetConfig":
        d = dict(d)
        d["features"] = FeatureConfig(**d["features"])
        d.setdefault("lane_encoder", "pointnet")  # checkpoints written before the options
        d.setdefault("use_map", True)
        return cls(**d)


def _mlp(i: int, h: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, h), nn.ReLU(), nn.Linear(h, o), nn.ReLU())


def attend_one(attn: nn.MultiheadAttention, query: torch.Tensor, tokens: torch.Tensor,
               ok: torch.Tensor) -> torch.Tensor:
    """``attn(query[:, None], tokens, tokens, key_padding_mask=~ok)[0][:, 0]`` for one query
    a sample, without projecting every token: ``query [B, d]``, ``tokens [B, T, d]``, ``ok
    [B, T]`` (True: attended; at least one a row) -> ``[B, d]``.

    Per head ``h`` (rows ``W_h`` of the key and value projections, ``q_h`` the scaled
    projected query): ``q_h . (W^k_h t_j + b^k_h) = (W^k_h^T q_h) . t_j + const``, and
    the weights sum to one, so ``sum_j a_hj (W^v_h t_j + b^v_h) = W^v_h (sum_j a_hj t_j)
    + b^v_h``: two products of ``B x H x T x d`` replace the ``B x T`` rows of both
    projections (the same parameters; equal up to rounding; no dropout)."""
    b, d = query.shape
    heads = attn.num_heads
    w_q, w_k, w_v = attn.in_proj_weight.view(3, heads, d // heads, d).unbind(0)
    b_q, _, b_v = attn.in_proj_bias.view(3, heads, d // heads).unbind(0)
    q = (torch.einsum("bd,hed->bhe", query, w_q) + b_q) * (d // heads) ** -0.5
    scores = torch.einsum("bhd,btd->bht", torch.einsum("bhe,hed->bhd", q, w_k), tokens)
    weights = torch.softmax(scores.masked_fill(~ok[:, None], float("-inf")), dim=-1)
    mean = torch.einsum("bht,btd->bhd", weights, tokens)  # [B, H, d]
    values = torch.einsum("bhd,hed->bhe", mean, w_v) + b_v  # [B, H, d / H]
    return attn.out_proj(values.reshape(b, d))


def _rotate(v: torch.Tensor, c: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    x, y = v[..., 0], v[..., 1]
    return torch.stack([c * x + s * y, -s * x + c * y], dim=-1)


def agent_frame(batch: dict, chunks: torch.Tensor) -> dict:
    """Agent-centric, scaled inputs: ``hist [B, H, 5]``, ``nbr [B, N, H, 5]``,
    ``lane [B, L, P, 5]`` (x, y, dx, dy or vx, vy, valid) and their token masks."""
    o, h = batch["origin"], batch["heading"]
    c, s = torch.cos(h), torch.sin(h)

    def states(x, mask, cc, ss, oo):
        pos = _rotate(x[..., :2] - oo, cc, ss) * SCALE
        vel = _rotate(x[..., 2:4], cc, ss) * SCALE
        return torch.cat([pos, vel, mask[..., None].float()], -1) * mask[..., None]

    hist = states(batch["hist"], batch["hist_mask"], c[:, None], s[:, None], o[:, None])
    nbr = states(batch["nbr"], batch["nbr_mask"], c[:, None, None], s[:, None, None],
                 o[:, None, None])
    idx = batch["lanes"].long()
    lane_ok = idx >= 0
    pts = chunks[idx.clamp(min=0)]  # [B, L, P, 2]
    pos = _rotate(pts - o[:, None, None], c[:, None, None], s[:, None, None]) * SCALE
    d = torch.diff(pos, dim=2, append=pos[:, :, -1:] * 2 - pos[:, :, -2:-1])
    lane = torch.cat([pos, d, torch.ones_like(pos[..., :1])], -1) * lane_ok[..., None, None]
    return {"hist": hist, "nbr": nbr, "nbr_ok": batch["nbr_mask"].any(-1), "lane": lane,
            "lane_ok": lane_ok}


class TrajectoryNet(nn.Module):
    def __init__(self, cfg: NetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        f, d = cfg.features, cfg.hidden
        self.target = _mlp(f.history * 5, d, d)
        self.neighbour = _mlp(f.history * 5, d, d)
        if cfg.lane_encoder == "flat":  # the piece's ordered points in one vector
            self.lane_point = _mlp(f.lane_points * 5, d, d)
            self.lane = nn.Identity()
        else:  # PointNet: per point, then max-pooled
            self.lane_point = _mlp(5, d // 2, d)
            self.lane = _mlp(d, d, d)
        self.attn = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.fuse = _mlp(2 * d, 2 * d, d)
        self.queries = nn.Parameter(torch.randn(cfg.modes, d) * 0.1)
        self.decode = nn.Sequential(nn.Linear(d, 2 * d), nn.ReLU(),
                                    nn.Linear(2 * d, f.future * 5 + 1))

    def forward(self, x: dict, h: torch.Tensor | None = None):
        """``x`` from :func:`agent_frame` (``h``: its :meth:`encode`, if already computed).
        Returns ``mu [B, K, F, 2]`` (m, agent frame), ``sigma [B, K, F, 2]`` (m), ``rho [B,
        K, F]`` and ``logits [B, K]``."""
        b = x["hist"].shape[0]
        out = self._decode(self.encode(x) if h is None else h)  # [B, K, F*5 + 1]
        f = self.cfg.features.future
        traj = out[..., :-1].reshape(b, self.cfg.modes, f, 5)
        mu = (torch.cumsum(traj[..., :2], dim=2) if self.cfg.cumulative else traj[..., :2]) \
            / SCALE
        # (contiguous first: the elementwise kernels are several times slower on the slices)
        sigma = nn.functional.softplus(traj[..., 2:4].contiguous()) + MIN_SIGMA
        rho = torch.tanh(traj[..., 4].contiguous()) * MAX_RHO
        return mu, sigma, rho, out[..., -1]

    def encode(self, x: dict) -> torch.Tensor:
        """The agent's context ``h [B, d]``: its history fused with what it attends to
        among its neighbours and lane pieces (``x`` from :func:`agent_frame`)."""
        b = x["hist"].shape[0]
        tgt = self.target(x["hist"].reshape(b, -1))
        nbr = self.neighbour(x["nbr"].reshape(b, x["nbr"].shape[1], -1))
        lanes = x["lane"]
        if self.cfg.lane_encoder == "flat":  # (one vector a piece: no pooling to do)
            lane = self.lane_point(lanes.reshape(b, lanes.shape[1], -1))
        else:
            lane = self.lane(self.lane_point(lanes).max(dim=2).values)
        tokens = torch.cat([tgt[:, None], nbr, lane], 1)
        lane_ok = x["lane_ok"] if self.cfg.use_map else torch.zeros_like(x["lane_ok"])
        ok = torch.cat([torch.ones(b, 1, dtype=torch.bool, device=tgt.device),
                        x["nbr_ok"], lane_ok], 1)
        return self.fuse(torch.cat([tgt, attend_one(self.attn, tgt, tokens, ok)], -1))

    def _decode(self, h: torch.Tensor) -> torch.Tensor:
        """``decode(h[:, None] + queries[None])``, ``h [B, d]`` -> ``[B, K, F*5 + 1]``,
        with the first layer split by linearity, ``W (h + q_k) + b = (W h + b) + W q_k``:
        it runs on B rows instead of B x K (the same parameters; equal up to rounding)."""
        first = self.decode[0]
        z = nn.functional.linear(h, first.weight, first.bias)[:, None] \
            + nn.functional.linear(self.queries, first.weight)[None]
        return self.decode[2](self.decode[1](z))


def to_world(mu, sigma, rho, origin, heading):
    """Means ``[B, K, F, 2]`` and covariances ``[B, K, F, 2, 2]`` in world coordinates."""
    c, s = torch.cos(heading), torch.sin(heading)
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)  # [B, 2, 2]
    world = torch.einsum("bij,bkfj->bkfi", rot, mu) + origin[:, None, None]
    sx, sy = sigma[..., 0], sigma[..., 1]
    cov = torch.stack([torch.stack([sx * sx, rho * sx * sy], -1),
                       torch.stack([rho * sx * sy, sy * sy], -1)], -2)
    cov = torch.einsum("bij,bkfjl,bml->bkfim", rot, cov, rot)
    return world, cov


def loss(mu, sigma, rho, logits, fut_local, reg_weight: float = 0.5,
         fde_weight: float = 0.0):
    """Winner-takes-all: bivariate Gaussian NLL of the winning mode + cross-entropy on its
    index + ``reg_weight`` x Huber on its mean. The winner minimises ADE + ``fde_weight``
    x FDE (0: the minADE mode). ``fut_local [B, F, 2]`` (agent frame, m)."""
    with torch.no_grad():
        err = (mu - fut_local[:, None]).norm(dim=-1)  # [B, K, F]
        best = (err.mean(-1) + fde_weight * err[..., -1]).argmin(1)
    rows = torch.arange(len(best), device=mu.device)
    m, sg, r = mu[rows, best], sigma[rows, best], rho[rows, best]
    dx = (fut_local - m) / sg
    one = 1 - r * r
    z = (dx[..., 0] ** 2 - 2 * r * dx[..., 0] * dx[..., 1] + dx[..., 1] ** 2) / one
    nll = (0.5 * z + torch.log(sg[..., 0] * sg[..., 1]) + 0.5 * torch.log(one)).mean(-1)
    ce = nn.functional.cross_entropy(logits, best)
    reg = nn.functional.huber_loss(m, fut_local, reduction="none").sum(-1).mean(-1)
    return (nll + reg_weight * reg).mean() + ce


def local_future(fut, origin, heading):
    """Ground truth ``fut [B, F, 2]`` (world) in the agent frame."""
    c, s = torch.cos(heading)[:, None], torch.sin(heading)[:, None]
    return _rotate(fut - origin[:, None], c, s)
