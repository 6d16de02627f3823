"""Graph convolutions on an open chain of vertices (Net-II's GCN, Pixel2Mesh-style residual blocks)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def chain_neighbour_sum(f: torch.Tensor) -> torch.Tensor:
    """Sum of the features of each vertex's chain neighbours (i - 1, i + 1): (B, T, C) -> (B, T, C)."""
    padded = F.pad(f, (0, 0, 1, 1))
    return padded[:, :-2] + padded[:, 2:]


class GraphConv(nn.Module):
    """``f_i' = W0 f_i + sum_{j in N(i)} W1 f_j`` on a chain (activation applied by the caller)."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.w0 = nn.Linear(c_in, c_out)
        self.w1 = nn.Linear(c_in, c_out, bias=False)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        """(B, T, C_in) -> (B, T, C_out)."""
        return self.w0(f) + self.w1(chain_neighbour_sum(f))


class ResGraphBlock(nn.Module):
    """Two graph convolutions with ReLU and an identity skip (Pixel2Mesh's GResBlock)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = GraphConv(channels, channels)
        self.conv2 = GraphConv(channels, channels)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return F.relu((f + self.conv2(F.relu(self.conv1(f)))) * 0.5)


class GCNDeformer(nn.Module):
    """Per-vertex offsets from per-vertex features.

    Args:
        c_in: input feature channels; hidden: width; blocks: residual blocks; c_out: offset dims (2).

    Forward: (B, T, c_in) -> (offsets (B, T, c_out), hidden features (B, T, hidden)).
    """

    def __init__(self, c_in: int, hidden: int = 64, blocks: int = 3, c_out: int = 2) -> None:
        super().__init__()
        self.inp = GraphConv(c_in, hidden)
        self.blocks = nn.Sequential(*[ResGraphBlock(hidden) for _ in range(blocks)])
        self.out = GraphConv(hidden, c_out)
        nn.init.normal_(self.out.w0.weight, std=1e-3)
        nn.init.normal_(self.out.w1.weight, std=1e-3)
        nn.init.zeros_(self.out.w0.bias)

    def forward(self, f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.blocks(F.relu(self.inp(f)))
        return self.out(h), h
