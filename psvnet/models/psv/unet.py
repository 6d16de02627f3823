"""A plain U-Net (Ronneberger et al. 2015) with GroupNorm: Net-I's encoder E1 (normals -> 2-class logits)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def conv_block(c_in: int, c_out: int) -> nn.Sequential:
    """Two 3x3 convolutions, each followed by GroupNorm and ReLU (GroupNorm: batch size 1 is the paper's)."""
    groups = max(1, min(8, c_out // 4))
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1, bias=False), nn.GroupNorm(groups, c_out), nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, padding=1, bias=False), nn.GroupNorm(groups, c_out), nn.ReLU(inplace=True),
    )


class UNet(nn.Module):
    """U-Net with ``levels`` down-samplings (channels ``base * 2**l``), bilinear up-sampling and skips.

    Args:
        in_channels: input channels (3 for normals).
        out_channels: output channels (2 logits).
        base: channels of the first level.
        levels: number of 2x down-samplings; inputs of any size are padded to a multiple of 2**levels.
    """

    def __init__(self, in_channels: int = 3, out_channels: int = 2, base: int = 16, levels: int = 4) -> None:
        super().__init__()
        widths = [base * 2 ** i for i in range(levels + 1)]
        self.levels = levels
        self.down = nn.ModuleList([conv_block(in_channels, widths[0])] +
                                  [conv_block(widths[i], widths[i + 1]) for i in range(levels)])
        self.up = nn.ModuleList([conv_block(widths[i + 1] + widths[i], widths[i]) for i in reversed(range(levels))])
        self.head = nn.Conv2d(widths[0], out_channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C_in, H, W) -> (B, C_out, H, W)."""
        h, w = x.shape[-2:]
        m = 2 ** self.levels
        x = F.pad(x, (0, (-w) % m, 0, (-h) % m), mode="replicate")
        skips = []
        for i, block in enumerate(self.down):
            x = block(x if i == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        skips.pop()
        for block in self.up:
            skip = skips.pop()
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block(torch.cat([x, skip], 1))
        return self.head(x)[..., :h, :w]
