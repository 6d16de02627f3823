"""Plain-PyTorch ResNet 18/34/50/101/152 (He et al. 2016) with torchvision's module names.

The state-dict keys (``conv1``, ``bn1``, ``layer1.0.conv1``, ``layer1.0.downsample.0`` ...,
``fc``) are exactly torchvision's, so a local torchvision-format ImageNet weights file (e.g.
``resnet152-394f9c45.pth``) loads with :func:`load_torchvision_weights`. Nothing is ever downloaded.
Initialisation follows torchvision (Kaiming-normal fan-out convolutions, BatchNorm 1/0).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from psvnet.models.weights import check_state_dict, listed, read_state_dict

# depth -> (block type, blocks per stage)
DEPTHS: dict[int, tuple[str, tuple[int, int, int, int]]] = {
    18: ("basic", (2, 2, 2, 2)),
    34: ("basic", (3, 4, 6, 3)),
    50: ("bottleneck", (3, 4, 6, 3)),
    101: ("bottleneck", (3, 4, 23, 3)),
    152: ("bottleneck", (3, 8, 36, 3)),
}


def stage_channels(depth: int) -> tuple[int, int, int, int, int]:
    """Output channels of (stem, layer1, layer2, layer3, layer4) for a ResNet ``depth``."""
    if depth not in DEPTHS:
        raise ValueError(f"ResNet depth must be one of {sorted(DEPTHS)}, got {depth!r}")
    return (64, 64, 128, 256, 512) if DEPTHS[depth][0] == "basic" else (64, 256, 512, 1024, 2048)


def conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    """3x3 convolution with padding 1, no bias."""
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with an identity (or 1x1 projection) shortcut (ResNet 18/34)."""

    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int = 1, downsample: nn.Module | None = None) -> None:
        super().__init__()
        self.conv1 = conv3x3(cin, planes, stride)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = conv3x3(planes, planes)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """1x1 -> 3x3 (strided, torchvision "v1.5") -> 1x1 x4 bottleneck (ResNet 50/101/152)."""

    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int = 1, downsample: nn.Module | None = None) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


class ResNet(nn.Module):
    """ResNet encoder with torchvision-compatible parameter names.

    Args:
        depth: 18, 34, 50, 101 or 152.
        num_classes: when given, adds global pooling and the ``fc`` classifier (torchvision's
            ImageNet model has 1000); None builds the encoder only.

    ``forward`` returns the five feature maps of :meth:`features` (stem, layer1..4) for an encoder,
    or (B, num_classes) logits when ``num_classes`` is set.
    """

    def __init__(self, depth: int, num_classes: int | None = None) -> None:
        super().__init__()
        channels = stage_channels(depth)
        kind, blocks = DEPTHS[depth]
        block: type[BasicBlock] | type[Bottleneck] = BasicBlock if kind == "basic" else Bottleneck
        self.depth = depth
        self.channels = channels
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        cin = 64
        for i, (planes, n) in enumerate(zip((64, 128, 256, 512), blocks, strict=True)):
            stride = 1 if i == 0 else 2
            downsample = None
            if stride != 1 or cin != planes * block.expansion:
                downsample = nn.Sequential(nn.Conv2d(cin, planes * block.expansion, 1, stride=stride, bias=False),
                                           nn.BatchNorm2d(planes * block.expansion))
            layers = [block(cin, planes, stride, downsample)]
            cin = planes * block.expansion
            layers += [block(cin, planes) for _ in range(n - 1)]
            setattr(self, f"layer{i + 1}", nn.Sequential(*layers))
        self.fc = nn.Linear(cin, num_classes) if num_classes is not None else None
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def stem(self, x: torch.Tensor) -> torch.Tensor:
        """conv1 + bn1 + relu: (B, 3, H, W) -> (B, 64, H/2, W/2) (before the max-pool)."""
        return self.relu(self.bn1(self.conv1(x)))

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Feature maps at strides 2, 4, 8, 16, 32 with :attr:`channels` channels."""
        x0 = self.stem(x)
        x1 = self.layer1(self.maxpool(x0))
        x2 = self.layer2(x1)
        x3 = self.layer3(x2)
        x4 = self.layer4(x3)
        return [x0, x1, x2, x3, x4]

    def forward(self, x: torch.Tensor) -> torch.Tensor | list[torch.Tensor]:
        feats = self.features(x)
        if self.fc is None:
            return feats
        return self.fc(torch.flatten(nn.functional.adaptive_avg_pool2d(feats[-1], 1), 1))


def resnet_layout(state: dict[str, torch.Tensor]) -> str:
    """What a state dict with torchvision ResNet names holds, e.g. "ResNet-34 weights" (for messages)."""
    blocks = tuple(len({k.split(".")[1] for k in state if k.startswith(f"layer{i}.")}) for i in range(1, 5))
    if not any(blocks):
        return f"no torchvision ResNet keys (first keys: {listed(list(state))})"
    kind = "bottleneck" if any(".conv3." in k for k in state) else "basic"
    depths = [d for d, layout in DEPTHS.items() if layout == (kind, blocks)]
    if depths:
        return f"ResNet-{depths[0]} weights"
    return f"a ResNet with {kind} blocks {'/'.join(map(str, blocks))} (no depth of {sorted(DEPTHS)})"


def load_torchvision_weights(model: ResNet, path: str | Path) -> None:
    """Load a local torchvision-format ResNet weights file (e.g. ``resnet152-394f9c45.pth``) into ``model``.

    Accepted: torchvision's key layout (``conv1.weight``, ``bn1.*``, ``layer1.0.conv1.weight``,
    ``layer1.0.downsample.0.weight`` ...), as a plain state dict or a checkpoint dict holding it
    under ``state_dict`` or ``model``, with or without a DataParallel ``module.`` prefix. The
    ``fc`` classifier is ignored when ``model`` has none; BatchNorm ``num_batches_tracked`` may be
    absent (torchvision's original files predate it). Every other key must be present with the
    right shape.

    Raises:
        DataError: the file is missing, not a state dict, or not the weights of this ResNet depth
            (the message lists a few missing / unexpected / wrong-shape keys and the depth found).
    """
    what = f"torchvision ResNet-{model.depth} weights"
    state = read_state_dict(path, what)
    if model.fc is None:
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    state = check_state_dict(model, state, path, what, resnet_layout(state),
                             "check that the file's ResNet depth matches the configured `depth`")
    model.load_state_dict(state)
