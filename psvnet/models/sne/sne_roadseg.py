"""SNE-RoadSeg (Fan, Wang, Cai, Liu, ECCV 2020): two ResNet encoders and a UNet++ decoder.

Follows the authors' published network (``RoadSeg``):

- Two ResNet encoders of the same depth, one for RGB, one for the surface-normal image.
- Fusion by element-wise sum at five levels (after the stem, layer1, layer2, layer3, layer4): the
  fused map continues down the RGB stream, the normal stream goes on unfused.
- A densely connected UNet++ decoder: node ``x{i}_{j}`` = two (3x3 conv, BN, ReLU) over the concat
  of ``x{i}_0 .. x{i}_{j-1}`` and the upsampled ``x{i+1}_{j-1}``; each upsampling is bilinear x2
  (align_corners=True) then 3x3 conv, BN, ReLU.
- ``final``: the same upsampling layer from the 1/2-resolution node ``x1_4`` to 2-class logits at
  full resolution. As in the published code it ends with BN + ReLU (logits are non-negative).
- Decoder initialisation as published: Xavier-normal with gain 0.02, zero biases, BN weights
  N(1, 0.02); the encoders keep ResNet initialisation or load ImageNet weights.

Deviation (documented): every upsampling targets the exact size of the skip it is concatenated with
(and ``final`` the input size), so inputs whose sides are not multiples of 32 (e.g. 192x624) work;
for multiples of 32 this is identical to the published x2 upsampling.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from psvnet.models.sne.resnet import ResNet, load_torchvision_weights


class ConvBlockNested(nn.Module):
    """(3x3 conv, BN, ReLU) x 2: a UNet++ node."""

    def __init__(self, cin: int, mid: int, cout: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, mid, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(mid)
        self.conv2 = nn.Conv2d(mid, cout, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.bn1(self.conv1(x)), inplace=True)
        return F.relu(self.bn2(self.conv2(x)), inplace=True)


class UpsampleLayer(nn.Module):
    """Bilinear upsampling (align_corners=True) to ``size``, then 3x3 conv, BN, ReLU."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        x = F.interpolate(x, size=size, mode="bilinear", align_corners=True)
        return F.relu(self.bn1(self.conv1(x)), inplace=True)


class SNERoadSeg(nn.Module):
    """SNE-RoadSeg network: (B, 3, H, W) RGB + (B, 3, H, W) normals -> (B, num_classes, H, W) logits.

    Args:
        depth: ResNet depth of both encoders (18, 34, 50, 101, 152; the paper uses 152).
        num_classes: output classes (2: not navigable / navigable).
        pretrained: optional local torchvision-format ImageNet weights file loaded into both
            encoders, the normals encoder's ``conv1`` included (as the authors' code does for
            surface normals); never downloaded.
    """

    def __init__(self, depth: int = 152, num_classes: int = 2, pretrained: str | Path | None = None) -> None:
        super().__init__()
        self.encoder_rgb = ResNet(depth)
        self.encoder_normal = ResNet(depth)
        if pretrained is not None:
            load_torchvision_weights(self.encoder_rgb, pretrained)
            self.encoder_normal.load_state_dict(self.encoder_rgb.state_dict())
        f = self.encoder_rgb.channels
        # nodes x{i}_{j}: level i (1 = 1/2 resolution ... 5 = 1/32), j = dense-skip column
        self.conv = nn.ModuleDict()
        self.up = nn.ModuleDict()
        for j in range(1, 5):
            for i in range(1, 6 - j):
                self.conv[f"{i}_{j}"] = ConvBlockNested(f[i - 1] * (j + 1), f[i - 1], f[i - 1])
                self.up[f"{i + 1}_{j - 1}"] = UpsampleLayer(f[i], f[i - 1])
        self.final = UpsampleLayer(f[0], num_classes)
        for module in (self.conv, self.up, self.final):
            for m in module.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.xavier_normal_(m.weight, gain=0.02)
                    nn.init.zeros_(m.bias)
                elif isinstance(m, nn.BatchNorm2d):
                    nn.init.normal_(m.weight, 1.0, 0.02)
                    nn.init.zeros_(m.bias)

    def encode(self, rgb: torch.Tensor, normals: torch.Tensor) -> list[torch.Tensor]:
        """The five fused maps x1_0 .. x5_0 (strides 2 .. 32)."""
        er, en = self.encoder_rgb, self.encoder_normal
        r = er.stem(rgb)
        n = en.stem(normals)
        r = r + n
        fused = [r]
        r, n = er.maxpool(r), en.maxpool(n)
        for name in ("layer1", "layer2", "layer3", "layer4"):
            r = getattr(er, name)(r)
            n = getattr(en, name)(n)
            r = r + n
            fused.append(r)
        return fused

    def forward(self, rgb: torch.Tensor, normals: torch.Tensor) -> torch.Tensor:
        if rgb.shape != normals.shape or rgb.ndim != 4 or rgb.shape[1] != 3:
            raise ValueError(f"SNERoadSeg expects rgb and normals of shape (B, 3, H, W), got "
                             f"{tuple(rgb.shape)} and {tuple(normals.shape)}")
        x: dict[tuple[int, int], torch.Tensor] = {(i + 1, 0): t for i, t in enumerate(self.encode(rgb, normals))}
        for j in range(1, 5):
            for i in range(1, 6 - j):
                below = x[i + 1, j - 1]
                skips = [x[i, k] for k in range(j)]
                up = self.up[f"{i + 1}_{j - 1}"](below, tuple(skips[0].shape[-2:]))
                x[i, j] = self.conv[f"{i}_{j}"](torch.cat([*skips, up], dim=1))
        return self.final(x[1, 4], tuple(rgb.shape[-2:]))
