"""Training-time augmentation in the agent frame.

**Reflection.** Mirroring a scene across the target's heading axis (y -> -y in the agent
frame) gives another physically valid scene: the history, the neighbours, the lane
pieces *and* the future are all mirrored, so the map is reflected with the traffic (a
counter-clockwise roundabout becomes a clockwise one, as driven on the left). Each
sample of a batch is mirrored with probability ``p`` from a seeded generator.
"""

from __future__ import annotations

import torch

_Y = (1, 3)  # y and vy (hist, nbr) / y and dy (lane) in the agent-frame features


def _flip(t: torch.Tensor, rows: torch.Tensor, dims: tuple[int, ...]) -> torch.Tensor:
    sign = torch.ones(t.shape[-1], dtype=t.dtype, device=t.device)
    sign[list(dims)] = -1.0
    rows = rows.to(t.device)
    factor = torch.where(rows.reshape((len(rows),) + (1,) * (t.ndim - 1)), sign,
                         torch.ones_like(sign))  # [B, 1, ..., C]
    return t * factor


def reflect(x: dict, fut_local: torch.Tensor, p: float, gen: torch.Generator):
    """Mirrors a random share ``p`` of the samples: ``x`` from :func:`models.net.agent_frame`
    (``hist [B, H, 5]``, ``nbr [B, N, H, 5]``, ``lane [B, L, P, 5]``) and ``fut_local
    [B, F, 2]``. Returns new ``(x, fut_local)``; the inputs are not changed."""
    if p <= 0:
        return x, fut_local
    rows = torch.rand(len(fut_local), generator=gen) < p
    out = dict(x)
    for k in ("hist", "nbr", "lane"):
        out[k] = _flip(x[k], rows, _Y)
    return out, _flip(fut_local, rows, (1,))
