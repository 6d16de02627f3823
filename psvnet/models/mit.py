"""SegFormer's Mix Transformer encoder (Xie et al., NeurIPS 2021), variants b0/b1/b2, plain PyTorch.

Building blocks, as in the authors' ``mix_transformer.py``:

- :class:`OverlapPatchEmbed`: strided convolution with overlapping patches (7x7 stride 4 for stage
  1, 3x3 stride 2 after), then LayerNorm; (B, C, H, W) -> tokens (B, N, D) and the new (H, W).
- :class:`EfficientSelfAttention`: multi-head attention whose keys/values come from a sequence
  shortened by a strided ``sr_ratio`` x ``sr_ratio`` convolution + LayerNorm (spatial reduction).
- :class:`MixFFN`: Linear -> 3x3 depth-wise conv -> GELU -> Linear (positional information comes
  from the depth-wise conv; no positional embedding).
- :class:`Block`: pre-norm attention and Mix-FFN with residuals and stochastic depth.
- :class:`MixTransformer`: four stages (patch embedding, blocks, LayerNorm) at strides 4, 8, 16, 32.

Initialisation as SegFormer's: truncated-normal (std 0.02) linears with zero bias, LayerNorm 1/0,
convolutions normal with std sqrt(2 / fan_out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class MiTSpec:
    """Hyper-parameters of a Mix Transformer variant (per stage)."""

    dims: tuple[int, int, int, int]
    depths: tuple[int, int, int, int]
    heads: tuple[int, int, int, int]
    sr_ratios: tuple[int, int, int, int] = (8, 4, 2, 1)
    mlp_ratio: int = 4


VARIANTS: dict[str, MiTSpec] = {
    "b0": MiTSpec(dims=(32, 64, 160, 256), depths=(2, 2, 2, 2), heads=(1, 2, 5, 8)),
    "b1": MiTSpec(dims=(64, 128, 320, 512), depths=(2, 2, 2, 2), heads=(1, 2, 5, 8)),
    "b2": MiTSpec(dims=(64, 128, 320, 512), depths=(3, 4, 6, 3), heads=(1, 2, 5, 8)),
}


def mit_spec(variant: str) -> MiTSpec:
    """The :class:`MiTSpec` of ``variant`` (``b0``, ``b1``, ``b2``)."""
    if variant not in VARIANTS:
        raise ValueError(f"MiT variant must be one of {sorted(VARIANTS)}, got {variant!r}")
    return VARIANTS[variant]


def tokens_to_map(x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """Tokens (B, H*W, C) -> feature map (B, C, H, W)."""
    return x.transpose(1, 2).reshape(x.shape[0], x.shape[2], hw[0], hw[1])


class DropPath(nn.Module):
    """Stochastic depth: drop the whole residual branch per sample with probability ``p`` (training)."""

    def __init__(self, p: float = 0.0) -> None:
        super().__init__()
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.p == 0.0 or not self.training:
            return x
        keep = 1.0 - self.p
        mask = x.new_empty((x.shape[0],) + (1,) * (x.ndim - 1)).bernoulli_(keep)
        return x * mask / keep


class OverlapPatchEmbed(nn.Module):
    """Overlapping patch embedding: (B, C, H, W) -> (B, N, D) tokens and the output (H', W')."""

    def __init__(self, cin: int, dim: int, patch: int, stride: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(cin, dim, patch, stride=stride, padding=patch // 2)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[int, int]]:
        x = self.proj(x)
        hw = (x.shape[2], x.shape[3])
        return self.norm(x.flatten(2).transpose(1, 2)), hw


class EfficientSelfAttention(nn.Module):
    """Multi-head self-attention with keys/values from a spatially reduced sequence (ratio ``sr``)."""

    def __init__(self, dim: int, heads: int, sr: int) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim {dim} must be divisible by heads {heads}")
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.proj = nn.Linear(dim, dim)
        self.sr_ratio = sr
        if sr > 1:
            self.sr = nn.Conv2d(dim, dim, sr, stride=sr)
            self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
        b, n, c = x.shape
        d = c // self.heads
        q = self.q(x).reshape(b, n, self.heads, d).transpose(1, 2)
        src = x
        if self.sr_ratio > 1:
            src = self.norm(self.sr(tokens_to_map(x, hw)).flatten(2).transpose(1, 2))
        k, v = self.kv(src).reshape(b, -1, 2, self.heads, d).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(b, n, c))


class MixFFN(nn.Module):
    """Linear -> 3x3 depth-wise conv -> GELU -> Linear."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.dwconv = nn.Conv2d(hidden, hidden, 3, padding=1, groups=hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
        x = self.fc1(x)
        x = self.dwconv(tokens_to_map(x, hw)).flatten(2).transpose(1, 2)
        return self.fc2(F.gelu(x))


class Block(nn.Module):
    """Transformer block: x + DropPath(Attn(LN(x))), then x + DropPath(MixFFN(LN(x)))."""

    def __init__(self, dim: int, heads: int, mlp_ratio: int, sr: int, drop_path: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = EfficientSelfAttention(dim, heads, sr)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = MixFFN(dim, dim * mlp_ratio)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
        x = x + self.drop_path(self.attn(self.norm1(x), hw))
        return x + self.drop_path(self.mlp(self.norm2(x), hw))


class Stage(nn.Module):
    """One MiT stage: overlapping patch embedding, one block per ``drop_paths`` entry, LayerNorm."""

    def __init__(self, cin: int, dim: int, patch: int, stride: int, heads: int, mlp_ratio: int, sr: int,
                 drop_paths: list[float]) -> None:
        super().__init__()
        self.patch_embed = OverlapPatchEmbed(cin, dim, patch, stride)
        self.blocks = nn.ModuleList(Block(dim, heads, mlp_ratio, sr, dp) for dp in drop_paths)
        self.norm = nn.LayerNorm(dim)

    def tokens(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[int, int]]:
        """(B, C, H, W) -> normalised tokens (B, N, dim) and their grid (H', W')."""
        x, hw = self.patch_embed(x)
        for block in self.blocks:
            x = block(x, hw)
        return self.norm(x), hw

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        t, hw = self.tokens(x)
        return tokens_to_map(t, hw)


class MixTransformer(nn.Module):
    """MiT encoder: (B, in_chans, H, W) -> four maps with ``spec.dims`` channels at strides 4/8/16/32.

    Args:
        variant: ``b0``, ``b1`` or ``b2``.
        in_chans: input channels.
        drop_path_rate: stochastic depth, rising linearly from 0 over all blocks (SegFormer: 0.1).
    """

    def __init__(self, variant: str = "b2", in_chans: int = 3, drop_path_rate: float = 0.1) -> None:
        super().__init__()
        spec = mit_spec(variant)
        self.spec = spec
        n_blocks = sum(spec.depths)
        rates = [drop_path_rate * i / max(n_blocks - 1, 1) for i in range(n_blocks)]
        self.stages = nn.ModuleList()
        start = 0
        for i in range(4):
            cin = in_chans if i == 0 else spec.dims[i - 1]
            patch, stride = (7, 4) if i == 0 else (3, 2)
            self.stages.append(Stage(cin, spec.dims[i], patch, stride, spec.heads[i],
                                     spec.mlp_ratio, spec.sr_ratios[i], rates[start:start + spec.depths[i]]))
            start += spec.depths[i]
        self.apply(init_segformer)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        return feats


def init_segformer(m: nn.Module) -> None:
    """SegFormer's weight initialisation for one module (use with ``Module.apply``)."""
    if isinstance(m, nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)
    elif isinstance(m, nn.Conv2d):
        fan_out = m.kernel_size[0] * m.kernel_size[1] * m.out_channels // m.groups
        nn.init.normal_(m.weight, 0.0, math.sqrt(2.0 / fan_out))
        if m.bias is not None:
            nn.init.zeros_(m.bias)
