"""VGG-16-style image feature extractor (IFE) of Net-II, the variant of Pixel2Mesh (Wang et al. 2018).

Layers (``base`` = 16 in Pixel2Mesh; channels scale with it): conv0_1-2 (base, stride 1), conv1_1-3
(2 base, stride 2), conv2_1-3 (4 base, stride 4), conv3_1-3 (8 base, stride 8), conv4_1-3 (16 base,
stride 16, 5x5 first), conv5_1-4 (32 base, stride 32, 5x5 first); returns conv2_3, conv3_3, conv4_3,
conv5_4. He (Kaiming-normal) initialisation: with PyTorch's default the features of the deeper
layers shrink towards zero at initialisation and the GCN learns only the mean polyline.
"""

from __future__ import annotations

import torch
from torch import nn


def _conv(c_in: int, c_out: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, k, stride=stride, padding=k // 2), nn.ReLU(inplace=True))


class VGG16P2M(nn.Module):
    """The IFE: (B, C, H, W) image -> [conv2_3, conv3_3, conv4_3, conv5_4] at strides 4, 8, 16, 32.

    Args:
        in_channels: input channels (3 normals or RGB, 6 both).
        base: channel multiplier (16 = Pixel2Mesh).
    """

    def __init__(self, in_channels: int = 3, base: int = 16) -> None:
        super().__init__()
        b = base
        self.stage0 = nn.Sequential(_conv(in_channels, b), _conv(b, b))
        self.stage1 = nn.Sequential(_conv(b, 2 * b, stride=2), _conv(2 * b, 2 * b), _conv(2 * b, 2 * b))
        self.stage2 = nn.Sequential(_conv(2 * b, 4 * b, stride=2), _conv(4 * b, 4 * b), _conv(4 * b, 4 * b))
        self.stage3 = nn.Sequential(_conv(4 * b, 8 * b, stride=2), _conv(8 * b, 8 * b), _conv(8 * b, 8 * b))
        self.stage4 = nn.Sequential(_conv(8 * b, 16 * b, 5, 2), _conv(16 * b, 16 * b), _conv(16 * b, 16 * b))
        self.stage5 = nn.Sequential(_conv(16 * b, 32 * b, 5, 2), _conv(32 * b, 32 * b), _conv(32 * b, 32 * b),
                                    _conv(32 * b, 32 * b))
        self.channels = (4 * b, 8 * b, 16 * b, 32 * b)
        for m in self.modules():  # He init keeps the activations' scale through 16 ReLU layers
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stage1(self.stage0(x))
        c2 = self.stage2(x)
        c3 = self.stage3(c2)
        c4 = self.stage4(c3)
        c5 = self.stage5(c4)
        return [c2, c3, c4, c5]
