"""A learned joint predictor: scene-level modes over a case's agents, on top of the shipped
ensemble's frozen marginals (issue 47).

**Inputs** (:func:`case_inputs`, numpy), per agent ``i`` of a case, in its own frame at
the present (x forward, positions x :data:`SCALE`): its recorded past ``[10, 2]``, the
ensemble's ``K = 6`` marginal modes subsampled every 0.5 s ``[6, 6, 2]`` and their
probabilities ``[6]``, its present pose and speed in the *scene frame* (the interesting
agent's present position and heading: ``x, y`` / 20 m, the cosine and sine of its
heading there, speed / 10 m/s) and whether it is the interesting agent: 104 numbers.
With ``context = E > 0`` (:class:`JointConfig`), also what the ensemble's members encoded
of the agent's scene, ``[E]`` (its history fused with its neighbours and lane pieces,
:meth:`models.net.TrajectoryNet.encode`, the members side by side): the map, which the
marginal modes show only through where they go. With ``game = G > 0``, also what the game
reads of the agent's modes, ``[G]``, given by the caller (the planner's
:func:`planner.joint.case_pairs.mode_readings`: each mode's expected unsafe encounters
with the others' modes and its egoism): the game's law taught to the predictor. With
``pairs``, also the game's unsafe mode pairs between every two agents ``[N, N, 6, 6]``
(the same function's), read as attention biases and in each agent's choice
(:mod:`models.joint_pairs`). The ensemble (encoder and decoder) is frozen: what is
trained is this head alone.

**Network** (``d`` = ``hidden``): each agent's inputs through an MLP to ``d`` (the
context, layer-normalised, through a linear map, and the game's readings through an MLP,
to ``d``, added to it); two
transformer layers over the case's agents (every agent attends to all, padding masked);
``J`` learned scene-mode queries added to every agent's token, with the embedding of
the scene mode's *anchor* (the agent's marginal mode that the covering selection of the
product of marginals, :func:`data.joint_select.cover_choices`, picks for it in joint
mode ``j``), and one more transformer layer over the agents *within* each scene mode,
so that a scene mode is decided jointly. Each (mode, agent) token gives weights over
the agent's six marginal modes (``softmax(g onehot(anchor) + f(z))``, ``g`` learned,
starting at 2) and a residual: the agent's trajectory in scene mode ``j`` is ``sum_k
w_jik m_ik + r_ji`` (agent frame, 30 steps of 0.1 s; the residual's last layer starts at
zero), and each scene mode a logit from the mean of its agents' tokens. So training
starts from the cover and learns what the marginals' product cannot: which agents'
modes go together, and how far to move them.

**Loss** (:func:`joint_loss`, joint winner-takes-all as in SceneTransformer / FJMP):
the winning scene mode ``j* = argmin_j mean_i ADE_ji`` over the case's agents; its
average displacement over every agent and step (m), plus cross-entropy on ``j*``, plus
the cross-entropy of the winning mode's choice of each agent's marginal mode against
the one nearest its truth (a direct signal for which agents' modes go together); with
``final_weight`` ``w``, the winner's final displacement weighted ``w`` beside its average.
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from data.cases import HISTORY

from .joint_pairs import PairBias, exact_attention

SCALE = 0.1
FUTURE = 30
SUB = np.arange(4, FUTURE, 5)  # the marginal modes' points every 0.5 s
_MODES_END = HISTORY * 2 + 6 * len(SUB) * 2  # feat: the past, then the modes' points
PROBS = slice(_MODES_END, _MODES_END + 6)  # then their probabilities
N_FEATURES = _MODES_END + 6 + 5 + 1


@dataclass(frozen=True)
class JointConfig:
    modes: int = 6
    hidden: int = 128
    heads: int = 4
    marginal_modes: int = 6
    anchor_gain: float = 2.0  # g's start (0: no anchors, the choice learned from nothing)
    dropout: float = 0.0  # in the transformer layers, while training
    context: int = 0  # E: the ensemble's encodings of each agent (0: not read)
    game: int = 0  # G: the game's readings of each agent's modes (0: not read)
    pairs: bool = False  # the game's unsafe mode pairs between agents, as attention biases

    def __post_init__(self) -> None:
        if not (1 <= self.modes <= 64 and self.hidden % self.heads == 0
                and self.marginal_modes == 6 and 0 <= self.dropout < 1
                and self.context >= 0 and self.game >= 0):
            raise ValueError("JointConfig: modes in [1, 64], hidden divisible by heads, "
                             "six marginal modes, dropout in [0, 1), context, game >= 0")

    def to_dict(self) -> dict:
        return asdict(self)


def to_frame(xy: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Points ``xy [N, ..., 2]`` in each agent's frame (``origin [N, 2]``, ``heading [N]``)."""
    c, s = np.cos(heading), np.sin(heading)
    shape = (len(origin),) + (1,) * (xy.ndim - 2)
    d = xy - origin.reshape(*shape, 2)
    c, s = c.reshape(shape), s.reshape(shape)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def from_frame(xy: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """The inverse of :func:`to_frame`: agent-frame points ``[..., N, T, 2]`` to the world."""
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], -1) + origin[:, None]


def case_inputs(case, modes: np.ndarray, probs: np.ndarray, anchor: np.ndarray,
                context: np.ndarray | None = None, game: np.ndarray | None = None,
                pairs: np.ndarray | None = None) -> dict:
    """The network's inputs of a :class:`data.cases.Case`, its agents' marginals (``modes
    [N, 6, 30, 2]`` world, ``probs [N, 6]``, ``context [N, E]`` or None), the game's
    readings ``game [N, G]`` and unsafe mode pairs ``pairs [N, N, 6, 6]`` (or None), and
    the anchors ``anchor [J, N]``: ``feat [N, 104]``, ``marg [N, 6, 30, 2]`` (agent
    frame, scaled), ``anchor [N, J]``, ``origin [N, 2]``, ``heading [N]``, and ``ctx [N,
    E]``, ``game [N, G]``, ``pairs [N, N, 6, 6]`` (uint8) if given."""
    now = HISTORY - 1
    origin, heading = case.xy[:, now], case.psi[:, now]
    past = to_frame(case.xy[:, :HISTORY], origin, heading) * SCALE
    marg = to_frame(modes, origin, heading) * SCALE
    e = case.interesting
    rel = to_frame(origin[None], origin[e:e + 1], heading[e:e + 1])[0] / 20.0
    dh = heading - heading[e]
    flag = np.zeros(case.n)
    flag[e] = 1.0
    feat = np.concatenate([past.reshape(case.n, -1), marg[:, :, SUB].reshape(case.n, -1),
                           probs, rel, np.cos(dh)[:, None], np.sin(dh)[:, None],
                           case.speed[:, now, None] / 10.0, flag[:, None]], 1)
    out = {"feat": feat.astype(np.float32), "marg": marg.astype(np.float32),
           "anchor": np.asarray(anchor, np.int64).T.copy(), "origin": origin,
           "heading": heading}
    for key, a in (("ctx", context), ("game", game)):
        if a is not None:
            out[key] = np.asarray(a, np.float32)
    if pairs is not None:
        out["pairs"] = np.asarray(pairs, np.uint8)
    return out


def _layer(d: int, heads: int, dropout: float = 0.0) -> nn.TransformerEncoderLayer:
    return nn.TransformerEncoderLayer(d, heads, 2 * d, dropout=dropout, batch_first=True)


class JointNet(nn.Module):
    def __init__(self, cfg: JointConfig) -> None:
        super().__init__()
        self.cfg, d = cfg, cfg.hidden
        self.embed = nn.Sequential(nn.Linear(N_FEATURES, d), nn.ReLU(), nn.Linear(d, d))
        if cfg.context:
            self.context = nn.Sequential(nn.LayerNorm(cfg.context), nn.Linear(cfg.context, d))
        if cfg.game:
            self.game = nn.Sequential(nn.Linear(cfg.game, d), nn.ReLU(), nn.Linear(d, d))
        if cfg.pairs:
            self.pair = PairBias(cfg.heads, d, cfg.marginal_modes)
        self.scene = nn.ModuleList([_layer(d, cfg.heads, cfg.dropout) for _ in range(2)])
        self.queries = nn.Parameter(torch.randn(cfg.modes, d) * 0.1)
        self.within = _layer(d, cfg.heads, cfg.dropout)
        self.pick = nn.Linear(d, cfg.marginal_modes)
        self.anchor = nn.Linear(cfg.marginal_modes, d)
        self.gain = nn.Parameter(torch.tensor(float(cfg.anchor_gain)),
                                 requires_grad=cfg.anchor_gain > 0)
        self.residual = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, FUTURE * 2))
        nn.init.zeros_(self.residual[2].weight)
        nn.init.zeros_(self.residual[2].bias)
        self.logit = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, 1))

    def forward(self, feat, marg, mask, anchor, ctx=None, game=None, pairs=None):
        """``feat [B, N, 104]``, ``marg [B, N, 6, 30, 2]``, ``mask [B, N]`` (True: an
        agent), ``anchor [B, J, N]`` (marginal mode indices), ``ctx [B, N, E]``, ``game
        [B, N, G]`` and ``pairs [B, N, N, 6, 6]`` (read if configured) -> ``traj [B, J,
        N, 30, 2]`` (agent frames, scaled), ``logits [B, J]`` and the choices' logits
        ``pick [B, J, N, 6]``."""
        with exact_attention() if self.cfg.pairs else nullcontext():
            return self._forward(feat, marg, mask, anchor, ctx, game, pairs)

    def _forward(self, feat, marg, mask, anchor, ctx, game, pairs):
        b, n, _ = feat.shape
        j = self.cfg.modes
        h = self.embed(feat)
        if self.cfg.context:
            h = h + self.context(ctx)
        if self.cfg.game:
            h = h + self.game(game)
        onehot = nn.functional.one_hot(anchor, self.cfg.marginal_modes).float()
        attend = {"src_key_padding_mask": ~mask}, {"src_key_padding_mask":
                                                   ~mask.repeat_interleave(j, 0)}
        if self.cfg.pairs:
            pairs = pairs.float()
            u, conflict = self.pair.anchored(pairs, onehot)
            attend = ({"src_mask": self.pair.scene_mask(pairs, feat[..., PROBS], mask)},
                      {"src_mask": self.pair.within_mask(u, mask)})
        for layer in self.scene:
            h = layer(h, **attend[0])
        z = h[:, None] + self.queries[None, :, None] + \
            (self.anchor(onehot) if self.cfg.anchor_gain > 0 else 0)
        if self.cfg.pairs:
            z = z + self.pair.conflict(conflict)
        z = self.within(z.reshape(b * j, n, -1), **attend[1]).reshape(b, j, n, -1)
        pick = self.pick(z) + self.gain * onehot  # [B, J, N, 6]
        if self.cfg.pairs:
            pick = pick + self.pair.avoid * conflict
        traj = torch.einsum("bjnk,bnktc->bjntc", torch.softmax(pick, -1), marg) + \
            self.residual(z).reshape(b, j, n, FUTURE, 2)
        m = mask[:, None, :, None].float()
        pooled = (z * m).sum(2) / m.sum(2).clamp(min=1)
        return traj, self.logit(pooled)[..., 0], pick


def joint_loss(traj, logits, gt, mask, pick=None, marg=None, fde_weight: float = 0.0,
               final_weight: float = 0.0):
    """Joint winner-takes-all (module docstring): ``traj [B, J, N, 30, 2]``, ``gt [B, N,
    30, 2]`` (agent frames, scaled), ``mask [B, N]``; with ``pick [B, J, N, 6]`` and
    ``marg [B, N, 6, 30, 2]``, also the cross-entropy of the winning mode's choices
    against each agent's nearest marginal mode (ADE); the winner minimises ADE +
    ``fde_weight`` x FDE (0: the minADE scene mode), and its regression adds
    ``final_weight`` x its FDE. Returns ``(loss, j* [B])``."""
    m = mask.float()
    with torch.no_grad():
        err = (traj - gt[:, None]).norm(dim=-1)  # [B, J, N, 30]
        ade = err.mean(-1) + fde_weight * err[..., -1]  # [B, J, N]
        best = ((ade * m[:, None]).sum(-1) / m.sum(-1)[:, None]).argmin(1)
    rows = torch.arange(len(best))
    win = traj[rows, best]  # [B, N, 30, 2]
    d = (win - gt).norm(dim=-1)  # [B, N, 30]
    reg = (((d.mean(-1) + final_weight * d[..., -1]) * m).sum() / m.sum()) / SCALE  # m
    loss = reg + nn.functional.cross_entropy(logits, best)
    if pick is not None:
        with torch.no_grad():
            near = (marg - gt[:, :, None]).norm(dim=-1).mean(-1).argmin(-1)  # [B, N]
        ce = nn.functional.cross_entropy(pick[rows, best].transpose(1, 2), near,
                                         reduction="none")
        loss = loss + (ce * m).sum() / m.sum()
    return loss, best


FORMAT, VERSION = "phmcts-joint", 1


def save_joint(path, cfg: JointConfig, net: JointNet, meta: dict):
    """Writes the joint head atomically (format ``phmcts-joint``, version 1)."""
    import json

    from .checkpoint import save_doc
    return save_doc(path, {"format": FORMAT, "version": VERSION, "config": cfg.to_dict(),
                           "state": net.state_dict(),
                           "meta": json.loads(json.dumps(meta, default=str))})


def load_joint(path) -> tuple[JointNet, dict]:
    """``(net, meta)`` of a joint checkpoint, validated (one line if unusable)."""
    from .checkpoint import CheckpointError, load_doc
    doc = load_doc(path, FORMAT, VERSION, "joint checkpoint")
    try:
        net = JointNet(JointConfig(**doc["config"]))
        net.load_state_dict(doc["state"])
        if not all(bool(torch.isfinite(t).all()) for t in net.state_dict().values()):
            raise ValueError("weights that are not finite")
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise CheckpointError(f"{path}: invalid joint checkpoint "
                              f"({type(e).__name__}: {str(e).splitlines()[0]})") from None
    net.eval()
    return net, doc.get("meta", {})


@torch.inference_mode()
def predict_joint(net: JointNet, case, modes: np.ndarray, probs: np.ndarray,
                  anchor: np.ndarray, context: np.ndarray | None = None,
                  game: np.ndarray | None = None, pairs: np.ndarray | None = None):
    """``(joint modes [J, N, 30, 2] world, probs [J])`` of a case from its agents'
    marginals (``modes [N, 6, 30, 2]`` world, ``probs [N, 6]``, ``context [N, E]``), the
    game's readings ``game [N, G]`` and unsafe mode pairs ``pairs [N, N, 6, 6]`` (each
    needed if the net reads it) and anchors ``[J, N]``."""
    for name, a, want in (("the ensemble's encodings (Marginals.context)", context,
                           net.cfg.context), ("the game's readings", game, net.cfg.game),
                          ("the game's unsafe mode pairs", pairs,
                           net.cfg.marginal_modes if net.cfg.pairs else 0)):
        if want and (a is None or a.shape[-1] != want):
            raise ValueError(f"this joint head reads {name} (last axis {want}): give them")
    x = case_inputs(case, modes, probs, anchor, context if net.cfg.context else None,
                    game if net.cfg.game else None, pairs if net.cfg.pairs else None)
    extra = [torch.from_numpy(x[k])[None] if k in x else None
             for k in ("ctx", "game", "pairs")]
    traj, logits, _ = net(torch.from_numpy(x["feat"])[None], torch.from_numpy(x["marg"])[None],
                       torch.ones(1, case.n, dtype=torch.bool),
                       torch.from_numpy(x["anchor"].T.copy())[None], *extra)
    local = traj[0].double().numpy() / SCALE  # [J, N, 30, 2]
    world = np.stack([from_frame(t, x["origin"], x["heading"]) for t in local])
    return world, torch.softmax(logits[0].double(), -1).numpy()
