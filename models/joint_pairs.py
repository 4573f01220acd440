"""The game's unsafe mode pairs read by the joint head as attention biases between agents
(issue 47; :class:`models.joint_net.JointConfig` ``pairs``).

The input, given by the caller (the planner's
:func:`planner.joint.case_pairs.mode_readings` with ``pairs``): ``pairs [B, N, N, K,
K]``, 1 where mode ``k`` of agent ``a`` and mode ``l`` of agent ``b`` meet (the game's
safety: grown boxes overlapping at some step), read from the marginals and the present
alone. Three readings of it, each starting at zero (so an untrained head is the head
without them):

* **between agents** (the two layers over a case's agents): head ``h``'s attention logit
  from ``a`` to ``b`` gains ``w_h . [any_kl U_abkl, p_a^T U_ab p_b]`` (whether the two
  can meet at all, and the product's mass on their meeting);
* **within a scene mode** ``j`` (its anchors ``k_ja``, the cover's choices): ``v_h
  U_ab(k_ja, k_jb)``, whether the two agents' anchored modes meet;
* **each agent's choice** in scene mode ``j``: ``c_jak = sum_b U_ab(k, k_jb)``, how many
  of the others' anchored modes its mode ``k`` would meet, added to its token through a
  linear map and to its choice's logits as ``alpha c_jak`` (``alpha`` learned): who must
  yield to whom in that scene.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch
from torch import nn


@contextmanager
def exact_attention():
    """The transformer layers' plain path while inside: torch 2.13's fused inference
    path of :class:`torch.nn.TransformerEncoderLayer` returns NaN with a float attention
    mask of shape ``[B H, N, N]`` (a finite one too), so a head that reads the pairs
    runs its layers as it trained them (``torch.backends.mha``'s switch, restored
    after)."""
    was = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        yield
    finally:
        torch.backends.mha.set_fastpath_enabled(was)


def _masked(bias: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``bias [B, H, N, N]`` with the padded keys (``mask [B, N]`` False) at ``-inf``, as
    a float attention mask ``[B H, N, N]``."""
    b, h, n, _ = bias.shape
    bias = bias.masked_fill(~mask[:, None, None, :], float("-inf"))
    return bias.reshape(b * h, n, n)


class PairBias(nn.Module):
    def __init__(self, heads: int, hidden: int, modes: int = 6) -> None:
        super().__init__()
        self.heads = heads
        self.scene = nn.Linear(2, heads)
        self.within = nn.Linear(1, heads)
        self.conflict = nn.Linear(modes, hidden)
        self.avoid = nn.Parameter(torch.zeros(()))
        for layer in (self.scene, self.within, self.conflict):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def scene_mask(self, pairs: torch.Tensor, probs: torch.Tensor,
                   mask: torch.Tensor) -> torch.Tensor:
        """``pairs [B, N, N, K, K]`` (float), ``probs [B, N, K]``, ``mask [B, N]`` -> the
        layers' attention mask ``[B H, N, N]`` over the case's agents."""
        meet = pairs.amax((-2, -1))
        mass = torch.einsum("zak,zabkl,zbl->zab", probs, pairs, probs)
        bias = self.scene(torch.stack([meet, mass], -1))  # [B, N, N, H]
        return _masked(bias.permute(0, 3, 1, 2), mask)

    @staticmethod
    def anchored(pairs: torch.Tensor, onehot: torch.Tensor):
        """``pairs [B, N, N, K, K]``, the anchors ``onehot [B, J, N, K]`` -> ``(u [B, J,
        N, N], c [B, J, N, K])``: whether two agents' anchored modes meet, and how many
        others' anchored modes each of an agent's modes meets."""
        c = torch.einsum("zabkl,zjbl->zjak", pairs, onehot)
        u = torch.einsum("zjak,zabkl,zjbl->zjab", onehot, pairs, onehot)
        return u, c

    def within_mask(self, u: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``u [B, J, N, N]``, ``mask [B, N]`` -> the attention mask ``[B J H, N, N]`` of
        the layer within each scene mode."""
        b, j, n, _ = u.shape
        bias = self.within(u[..., None]).permute(0, 1, 4, 2, 3).reshape(b * j, -1, n, n)
        return _masked(bias, mask.repeat_interleave(j, 0))
