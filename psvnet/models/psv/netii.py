"""Net-II's encoder E2: the IFE (VGG-16 style) plus a residual GCN that moves an open polyline twice."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from psvnet.models.psv.gcn import GCNDeformer
from psvnet.models.psv.vgg import VGG16P2M


def initial_polyline(n_vertices: int, size: tuple[int, int], prior: np.ndarray | None = None,
                     margin: float = 0.0) -> torch.Tensor:
    """Initial vertices (T, 2): x evenly spaced from the left to the right border, left to right.

    Decision: y follows the 0.5 level line of the prior per column (the top edge of the topmost
    pixel with prior >= 0.5; the bottom border where a column never reaches 0.5); without a prior a
    horizontal line at 2/3 of the height.

    Args:
        size: (H, W); prior: (H, W) navigable probability or None;
        margin: the end vertices sit ``margin`` px outside the side borders (as the auxiliary points).
    """
    h, w = size
    xs = np.linspace(-0.5 - margin, w - 0.5 + margin, n_vertices)
    if prior is None:
        ys = np.full(n_vertices, h * 2.0 / 3.0 - 0.5)
    else:
        cols = np.clip(np.round(xs), 0, w - 1).astype(int)
        above = prior[:, cols] >= 0.5
        first = np.where(above.any(axis=0), above.argmax(axis=0), h)
        ys = first - 0.5
    return torch.tensor(np.stack([xs, ys], axis=1), dtype=torch.float32)


def sample_features(maps: list[torch.Tensor], vertices: torch.Tensor, size: tuple[int, int],
                    norms: nn.ModuleList | None = None) -> torch.Tensor:
    """Bilinear samples of every feature map at the vertices, concatenated with the normalised coordinates.

    Args:
        maps: feature maps (B, C_l, H_l, W_l) covering the whole image.
        vertices: (B, T, 2) pixel coordinates (x, y) in the (H, W) = ``size`` image.
        norms: optional per-level LayerNorm applied to each level's samples.

    Returns:
        (B, T, sum C_l + 2).
    """
    h, w = size
    grid = torch.stack([(vertices[..., 0] + 0.5) / w * 2 - 1, (vertices[..., 1] + 0.5) / h * 2 - 1], dim=-1)
    feats = [F.grid_sample(m, grid[:, None], mode="bilinear", padding_mode="border", align_corners=False)[:, :, 0]
             for m in maps]
    feats = [f.transpose(1, 2) for f in feats]
    if norms is not None:
        feats = [norm(f) for norm, f in zip(norms, feats, strict=True)]
    return torch.cat(feats + [grid], dim=-1)


class ColumnStart(nn.Module):
    """Net-II's learned, per-frame start (``net2_init: columns``, a departure): each vertex's y is a soft-argmax
    over the rows of its own column of a boundary score map, so E2 can put a vertex on a kerb anywhere in its
    column in one step instead of reaching it by two local GCN moves from the prior's fixed line.

    The score map is computed at the input size from two 3x3 convolutions on the image plus a 1x1 projection
    of each IFE level (upsampled bilinearly: the context that tells one ridge from another). Bins are the
    rows' top edges ``r - 0.5`` (the region then starts at row r) and one extra bin, the column empty
    (``H - 0.5 + margin``, the bottom row's score). A fixed Gaussian log-bias around the initial polyline's y
    (std ``spread`` x H rows) and a zero-initialised score layer make the untrained start the prior's line,
    softened; training moves it. The GCN then refines it as from the fixed start.

    Args:
        in_channels: image channels; context: the IFE levels' channels; size: (H, W); init: (T, 2) vertices.
        width: channels of the score branch; margin: the empty bin's offset below the image; spread: see above.
    """

    def __init__(self, in_channels: int, context: tuple[int, ...], size: tuple[int, int], init: torch.Tensor,
                 width: int = 16, margin: float = 0.0, spread: float = 0.25) -> None:
        super().__init__()
        h, w = size
        self.size = (int(h), int(w))
        self.local = nn.Sequential(nn.Conv2d(in_channels, width, 3, padding=1), nn.ReLU(inplace=True),
                                   nn.Conv2d(width, width, 3, padding=1))
        self.context = nn.ModuleList([nn.Conv2d(c, width, 1) for c in context])
        self.score = nn.Conv2d(width, 1, 3, padding=1)
        nn.init.zeros_(self.score.weight)
        nn.init.zeros_(self.score.bias)
        rows = torch.arange(h + 1, dtype=torch.float32) - 0.5
        rows[h] = h - 0.5 + margin
        bias = -0.5 * ((rows[None, :] - init[:, 1:2].float()) / (spread * h)) ** 2
        self.register_buffer("rows", rows, persistent=False)
        self.register_buffer("bias", bias, persistent=False)
        self.register_buffer("grid_x", (init[:, 0].float() + 0.5) / w * 2 - 1, persistent=False)
        self.register_buffer("grid_y", (torch.arange(h, dtype=torch.float32) + 0.5) / h * 2 - 1, persistent=False)

    def forward(self, image: torch.Tensor, maps: list[torch.Tensor]) -> torch.Tensor:
        """(B, C, H, W) image and the IFE maps -> (B, T) start y per vertex (pixels)."""
        h, w = self.size
        f = self.local(image)
        for proj, m in zip(self.context, maps, strict=True):
            f = f + F.interpolate(proj(m), size=(h, w), mode="bilinear", align_corners=False)
        score = self.score(F.relu(f))
        t = self.grid_x.shape[0]
        grid = torch.stack([self.grid_x.view(1, t).expand(h, t), self.grid_y.view(h, 1).expand(h, t)], -1)
        cols = F.grid_sample(score, grid[None].expand(image.shape[0], -1, -1, -1).to(score.dtype),
                             mode="bilinear", padding_mode="border", align_corners=False)[:, 0]  # (B, H, T)
        logits = torch.cat([cols, cols[:, -1:]], 1).transpose(1, 2) + self.bias  # (B, T, H + 1)
        return (logits.softmax(-1) * self.rows).sum(-1)


class NetII(nn.Module):
    """E2: image -> polyline. IFE runs once; the GCN moves the vertices twice, re-sampling the features.

    Each level's sampled features pass a LayerNorm (decision: the four levels differ in scale by
    orders of magnitude, and unnormalised they either vanish or blow the first offsets up).

    Args:
        in_channels: image channels (3 or 6).
        size: input (H, W).
        init: (T, 2) initial vertices in pixels (see :func:`initial_polyline`).
        base: IFE width; hidden, blocks: GCN width and residual blocks.
        margin: end vertices slide along x = -0.5 - margin and x = W - 0.5 + margin (their x is fixed).
        column_start: start from a learned :class:`ColumnStart` (a departure) instead of ``init``'s y.

    Decision: a vertex's x stays within +-0.45 of the initial spacing around its initial x (so the
    chain never folds over itself: vertices that pass each other make the even-odd region flip and
    training collapse), and y is clamped to [-0.5, H - 0.5 + margin] (a hard clamp: with a
    straight-through gradient the vertices below a non-navigable bottom border run away downwards,
    the offsets grow without bound and training diverges).
    """

    def __init__(self, in_channels: int, size: tuple[int, int], init: torch.Tensor, base: int = 16,
                 hidden: int = 64, blocks: int = 3, margin: float = 0.0, column_start: bool = False) -> None:
        super().__init__()
        self.size = (int(size[0]), int(size[1]))
        self.margin = float(margin)
        self.ife = VGG16P2M(in_channels, base)
        c = sum(self.ife.channels) + 2
        self.norms = nn.ModuleList([nn.LayerNorm(ch) for ch in self.ife.channels])
        self.gcn1 = GCNDeformer(c, hidden, blocks)
        self.gcn2 = GCNDeformer(c + hidden, hidden, blocks)
        self.register_buffer("init", init.clone().float())
        mask = torch.ones(init.shape[0], 2)
        mask[0, 0] = mask[-1, 0] = 0.0
        self.register_buffer("move_mask", mask)
        spacing = (init[1:, 0] - init[:-1, 0]).abs().min().item() if init.shape[0] > 1 else 1.0
        self.register_buffer("x_low", init[:, 0].float() - 0.45 * spacing, persistent=False)
        self.register_buffer("x_high", init[:, 0].float() + 0.45 * spacing, persistent=False)
        self.column_start = (ColumnStart(in_channels, self.ife.channels, self.size, init, 2 * base, self.margin)
                             if column_start else None)

    def _move(self, vertices: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        """Add offsets (units of half the image size); keep x in the vertex's slot, y in the image."""
        h, w = self.size
        moved = vertices + offsets * self.move_mask * offsets.new_tensor([w / 2.0, h / 2.0])
        m = self.margin
        x = torch.minimum(torch.maximum(moved[..., 0], self.x_low), self.x_high)
        y = moved[..., 1].clamp(-0.5, h - 0.5 + m)
        return torch.stack([x, y], -1)

    def forward(self, image: torch.Tensor, init: torch.Tensor | None = None) -> list[torch.Tensor]:
        """(B, C, H, W) image -> [vertices after move 1, after move 2], each (B, T, 2) pixel coordinates.

        ``init``: optional (B, T, 2) per-frame start vertices with the x of :attr:`init` (default: the
        fixed :attr:`init` for every frame, or with ``column_start`` the learned start's y at :attr:`init`'s x)."""
        if tuple(image.shape[-2:]) != self.size:
            raise ValueError(f"Net-II expects images of size {self.size}, got {tuple(image.shape[-2:])}")
        maps = self.ife(image)
        v0 = self.init.to(image.dtype).expand(image.shape[0], -1, -1) if init is None else init.to(image.dtype)
        if init is None and self.column_start is not None:
            v0 = torch.stack([v0[..., 0], self.column_start(image, maps)], -1)
        off1, hidden = self.gcn1(sample_features(maps, v0, self.size, self.norms))
        v1 = self._move(v0, off1)
        off2, _ = self.gcn2(torch.cat([sample_features(maps, v1, self.size, self.norms), hidden], -1))
        return [v1, self._move(v1, off2)]
