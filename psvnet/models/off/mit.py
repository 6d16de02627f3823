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

:func:`load_mit_weights` loads a local ImageNet weights file in the NVlabs, HuggingFace or
mmsegmentation key layout into a :class:`MixTransformer`; nothing is ever downloaded.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from psvdata.errors import DataError
from psvnet.models.weights import check_state_dict, listed, read_state_dict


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
        self.variant = variant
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


# --- local ImageNet weights -----------------------------------------------------------------------

# published MiT encoders (dims, depths), to name what a weights file holds; b3-b5 only for messages
PUBLISHED: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    **{name: (spec.dims, spec.depths) for name, spec in VARIANTS.items()},
    "b3": ((64, 128, 320, 512), (3, 4, 18, 3)),
    "b4": ((64, 128, 320, 512), (3, 8, 27, 3)),
    "b5": ((64, 128, 320, 512), (3, 6, 40, 3)),
}

# classifier / segmentation heads in the public files: not part of the encoder, ignored
IGNORED_PREFIXES = ("head.", "classifier.", "decode_head.")

# layout -> (key that identifies it, renames to our names applied in order with re.sub)
LAYOUTS: dict[str, tuple[str, list[tuple[str, str | Callable[[re.Match[str]], str]]]]] = {
    "NVlabs SegFormer (mit_b*.pth)": ("patch_embed1.proj.weight", [
        (r"^patch_embed(\d)\.", lambda m: f"stages.{int(m[1]) - 1}.patch_embed."),
        (r"^block(\d)\.(\d+)\.", lambda m: f"stages.{int(m[1]) - 1}.blocks.{m[2]}."),
        (r"^norm(\d)\.", lambda m: f"stages.{int(m[1]) - 1}.norm."),
        (r"\.mlp\.dwconv\.dwconv\.", ".mlp.dwconv."),
    ]),
    "HuggingFace transformers Segformer": ("encoder.patch_embeddings.0.proj.weight", [
        (r"^encoder\.patch_embeddings\.(\d)\.layer_norm\.", r"stages.\1.patch_embed.norm."),
        (r"^encoder\.patch_embeddings\.(\d)\.", r"stages.\1.patch_embed."),
        (r"^encoder\.block\.(\d)\.(\d+)\.", r"stages.\1.blocks.\2."),
        (r"^encoder\.layer_norm\.(\d)\.", r"stages.\1.norm."),
        (r"\.layer_norm_1\.", ".norm1."),
        (r"\.layer_norm_2\.", ".norm2."),
        (r"\.attention\.self\.query\.", ".attn.q."),
        (r"\.attention\.self\.key\.", ".attn.k."),
        (r"\.attention\.self\.value\.", ".attn.v."),
        (r"\.attention\.self\.sr\.", ".attn.sr."),
        (r"\.attention\.self\.layer_norm\.", ".attn.norm."),
        (r"\.attention\.output\.dense\.", ".attn.proj."),
        (r"\.mlp\.dense1\.", ".mlp.fc1."),
        (r"\.mlp\.dwconv\.dwconv\.", ".mlp.dwconv."),
        (r"\.mlp\.dense2\.", ".mlp.fc2."),
    ]),
    "mmsegmentation MixVisionTransformer": ("layers.0.0.projection.weight", [
        (r"^layers\.(\d)\.0\.projection\.", r"stages.\1.patch_embed.proj."),
        (r"^layers\.(\d)\.0\.norm\.", r"stages.\1.patch_embed.norm."),
        (r"^layers\.(\d)\.1\.(\d+)\.", r"stages.\1.blocks.\2."),
        (r"^layers\.(\d)\.2\.", r"stages.\1.norm."),
        (r"\.attn\.attn\.in_proj_(weight|bias)$", r".attn.in_proj.\1"),
        (r"\.attn\.attn\.out_proj\.", ".attn.proj."),
        (r"\.ffn\.layers\.0\.", ".mlp.fc1."),
        (r"\.ffn\.layers\.1\.", ".mlp.dwconv."),
        (r"\.ffn\.layers\.4\.", ".mlp.fc2."),
    ]),
}


def _regroup(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Bring renamed tensors to our module structure: separate key/value (``attn.k``, ``attn.v``)
    concatenated into the fused ``attn.kv``; a packed ``attn.in_proj`` (q, k, v rows) split into
    ``attn.q`` and ``attn.kv``; 1x1-convolution MLP weights (out, in, 1, 1) squeezed to (out, in)."""
    out = {}
    for key, value in state.items():
        if ".attn.k." in key and key.replace(".attn.k.", ".attn.v.") in state:
            out[key.replace(".attn.k.", ".attn.kv.")] = torch.cat([value, state[key.replace(".attn.k.", ".attn.v.")]])
        elif ".attn.v." in key and key.replace(".attn.v.", ".attn.k.") in state:
            continue
        elif ".attn.in_proj." in key and value.shape[0] % 3 == 0:
            q, kv = value.split([value.shape[0] // 3, 2 * value.shape[0] // 3])
            out[key.replace(".attn.in_proj.", ".attn.q.")] = q
            out[key.replace(".attn.in_proj.", ".attn.kv.")] = kv
        elif re.search(r"\.mlp\.fc[12]\.weight$", key) and value.ndim == 4 and value.shape[2:] == (1, 1):
            out[key] = value[:, :, 0, 0]
        else:
            out[key] = value
    return out


def _describe(state: dict[str, torch.Tensor]) -> str:
    """What a state dict under our names holds, e.g. "MiT-b2 (dims 64/128/320/512, depths 3/4/6/3)"."""
    dims = tuple(state[k].shape[0] if (k := f"stages.{i}.patch_embed.proj.weight") in state else 0
                 for i in range(4))
    depths = tuple(len({k.split(".")[3] for k in state if k.startswith(f"stages.{i}.blocks.")}) for i in range(4))
    names = [f"MiT-{name}" for name, layout in PUBLISHED.items() if layout == (dims, depths)]
    shape = f"dims {'/'.join(map(str, dims))}, depths {'/'.join(map(str, depths))}"
    return f"{names[0]} ({shape})" if names else f"an unknown MiT ({shape})"


def load_mit_weights(model: MixTransformer, path: str | Path) -> str:
    """Load a local MiT / SegFormer ImageNet weights file into ``model``; returns the layout found.

    Accepted key layouts (as a plain state dict or under ``state_dict`` / ``model``):

    - NVlabs SegFormer ``mit_b*.pth``: ``patch_embed1.proj.weight``, ``block1.0.attn.q.weight``,
      ``block1.0.attn.kv.weight``, ``block1.0.attn.sr.weight``, ``block1.0.mlp.dwconv.dwconv.weight``,
      ``norm1.weight`` ...; also with the ``backbone.`` prefix of mmseg 0.x SegFormer checkpoints.
    - HuggingFace transformers ``SegformerForImageClassification`` / ``SegformerModel`` /
      ``SegformerForSemanticSegmentation`` (``pytorch_model.bin``): ``segformer.encoder.patch_embeddings.0.proj``,
      ``segformer.encoder.block.0.0.attention.self.query`` with separate ``key`` / ``value``
      (concatenated into our fused ``kv``), ``attention.self.sr`` / ``layer_norm``,
      ``attention.output.dense``, ``layer_norm_1`` / ``_2``, ``mlp.dense1`` / ``dwconv.dwconv`` /
      ``dense2``, ``segformer.encoder.layer_norm.0`` ...; the ``segformer.`` prefix is optional.
    - mmsegmentation ``MixVisionTransformer`` (``mit.py``, v0.20+ and 1.x, and what
      ``tools/model_converters/mit2mmseg.py`` writes): ``layers.0.0.projection``,
      ``layers.0.1.0.attn.attn.in_proj_weight`` (q, k, v packed: split into ``q`` and ``kv``),
      ``attn.attn.out_proj``, ``ffn.layers.0`` / ``1`` / ``4`` (1x1 convolutions), ``layers.0.2`` ...;
      with or without ``backbone.``.

    Classifier and segmentation heads (``head.*``, ``classifier.*``, ``decode_head.*``) are ignored;
    every encoder tensor must be present with the right shape.

    Raises:
        DataError: the file is missing, not a state dict, in none of these layouts, or another
            variant (the message lists a few missing / unexpected / wrong-shape keys and the variant found).
    """
    what = f"MiT-{model.variant} ImageNet encoder weights"
    state = {k.removeprefix("backbone.").removeprefix("segformer."): v for k, v in read_state_dict(path, what).items()}
    state = {k: v for k, v in state.items() if not k.startswith(IGNORED_PREFIXES)}
    layouts = [name for name, (marker, _) in LAYOUTS.items() if marker in state]
    if not layouts:
        raise DataError(path, f"{what} in one of the layouts: {'; '.join(LAYOUTS)}",
                        f"none of them (first keys: {listed(list(state))})")
    layout = layouts[0]
    for pattern, repl in LAYOUTS[layout][1]:
        state = {re.sub(pattern, repl, k): v for k, v in state.items()}
    state = check_state_dict(model, _regroup(state), path, what, f"{layout} weights of {_describe(state)}",
                             "check that the file's MiT variant matches the configured `variant`")
    model.load_state_dict(state)
    return layout
