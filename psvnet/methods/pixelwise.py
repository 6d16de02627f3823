"""Shared machinery of the fully supervised pixel-wise baselines (SNE-RoadSeg, OFF-Net).

Both train with cross-entropy on the labelled subset only (ignore value 255), SGD (lr 1e-3,
momentum 0.9, weight decay 5e-4) and a step schedule (lr x 0.9 every 25 epochs); at label fraction 0
there is nothing to train and the seeded, untrained network is what gets evaluated.

RGB normalisation (**decision**): RGB in [0, 1] is standardised with the ImageNet mean/std inside
the method (``rgb_norm: imagenet``), the statistics ImageNet-initialised ResNets expect and what
SegFormer uses; ``rgb_norm: none`` feeds [0, 1] as SNE-RoadSeg's published data loader did. Normals
are fed as they come, in [-1, 1] (already zero-centred), in both methods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from psvdata.labels import IGNORE
from psvnet.methods.base import Method

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
RgbNorm = Literal["imagenet", "none"]


@dataclass(frozen=True)
class PixelwiseConfig:
    """What both baselines' configs share (their ``Config`` subclasses this).

    Attributes:
        pretrained: local ImageNet weights file of the encoder, or None (from scratch).
        rgb_norm: ``imagenet`` (standardise RGB with ImageNet mean/std) or ``none`` (feed [0, 1]).
        lr, momentum, weight_decay: SGD settings (both published recipes: lr 1e-3; demo: x 3, chosen on validation
            by ``psvnet tune`` for both baselines on both datasets, :mod:`psvnet.tune`).
        lr_step_epochs, lr_gamma: step-decay period (epochs of the whole training pool, converted to optimiser
            steps: see :meth:`PixelwiseMethod.make_schedulers`) and factor.
    """

    pretrained: str | None = None
    rgb_norm: RgbNorm = "imagenet"
    lr: float = 3e-3
    momentum: float = 0.9
    weight_decay: float = 5e-4
    lr_step_epochs: int = 25
    lr_gamma: float = 0.9


def count_parameters(module: nn.Module) -> int:
    """Number of parameters (trainable or not) of ``module``."""
    return sum(p.numel() for p in module.parameters())


def masked_cross_entropy(logits: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Mean cross-entropy over the pixels whose label is not ``IGNORE``.

    Args:
        logits: (B, C, H, W) float.
        label: (B, H, W) int64 in {0 .. C-1, IGNORE}, same (H, W) as ``logits``.

    Returns:
        Scalar; exactly 0 (still attached to the graph, so ``backward`` works) when no pixel is
        labelled.
    """
    if logits.shape[0] != label.shape[0] or logits.shape[-2:] != label.shape[-2:]:
        raise ValueError(f"logits {tuple(logits.shape)} and label {tuple(label.shape)} disagree in batch or size")
    total = F.cross_entropy(logits, label, ignore_index=IGNORE, reduction="sum")
    valid = (label != IGNORE).sum()
    return total / valid.clamp(min=1)


def exposed_label(batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """The batch's (B, H, W) int64 label with frames whose ``has_label`` is False set to ``IGNORE``."""
    label = batch["label"].long()
    if "has_label" in batch:
        keep = batch["has_label"].to(label.device).bool().view(-1, 1, 1)
        label = torch.where(keep, label, torch.full_like(label, IGNORE))
    return label


class PixelwiseMethod(Method):
    """A supervised network mapping (rgb, normals) to 2-class logits, trained with cross-entropy.

    Subclasses build ``self.net`` (a module called as ``net(rgb, normals) -> (B, 2, h, w)`` logits)
    in ``__init__``, call :meth:`_announce` and implement :meth:`load_pretrained`. Their ``Config``
    subclasses :class:`PixelwiseConfig`.
    """

    net: nn.Module

    def __init__(self, config: Any, input_size: tuple[int, int], prior: np.ndarray | None = None) -> None:
        super().__init__(config, input_size, prior)
        self.register_buffer("rgb_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("rgb_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def _announce(self, description: str) -> None:
        """Record the parameter count once the network is built and print it (one line, stdout)."""
        self.n_parameters = count_parameters(self.net)
        print(f"{self.name}: {description}, {self.n_parameters / 1e6:.2f} M parameters, "
              f"input {self.input_size[0]}x{self.input_size[1]}")

    @property
    def initialisation(self) -> str:
        """``ImageNet-initialised from <file>`` when ``pretrained`` is set, else ``from scratch``."""
        return f"ImageNet-initialised from {self.config.pretrained}" if self.config.pretrained else "from scratch"

    def load_pretrained(self) -> None:
        """Load the configured local ImageNet weights file (``pretrained``) into the encoder(s), once."""
        raise NotImplementedError

    def on_epoch_start(self, epoch: int, epochs: int) -> None:
        """At epoch 0 (a fresh run), load the ImageNet weights if configured."""
        if epoch == 0:
            self.load_pretrained()

    def logits(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """(B, 2, h, w) logits of the network for a batch (``rgb`` in [0, 1], ``normals`` in [-1, 1])."""
        rgb = batch["rgb"].float()
        if self.config.rgb_norm == "imagenet":
            rgb = (rgb - self.rgb_mean) / self.rgb_std
        return self.net(rgb, batch["normals"].float())

    def target(self, label: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """The label brought to the logits' (h, w) (identity here; OFF-Net downsamples)."""
        return label

    def forward(self, batch: dict[str, torch.Tensor], epoch: int) -> dict[str, torch.Tensor]:
        """Cross-entropy of the logits against the exposed label; keys ``loss``, ``ce``."""
        logits = self.logits(batch)
        label = self.target(exposed_label(batch).to(logits.device), (logits.shape[2], logits.shape[3]))
        loss = masked_cross_entropy(logits, label)
        return {"loss": loss, "ce": loss.detach()}

    def make_optimizers(self) -> list[torch.optim.Optimizer]:
        """SGD over all parameters with the configured lr, momentum and weight decay."""
        c = self.config
        return [torch.optim.SGD(self.parameters(), lr=c.lr, momentum=c.momentum, weight_decay=c.weight_decay)]

    def make_schedulers(self, optimizers: list[torch.optim.Optimizer], epochs: int = 1, steps_per_epoch: int = 1,
                        full_epoch_steps: int = 1) -> list[Any]:
        """The published step decay, defined in optimiser steps: lr x ``lr_gamma`` every ``lr_step_epochs``
        epochs *of the whole training pool* (``lr_step_epochs x full_epoch_steps`` steps), applied at the
        epoch boundaries of this run. A 1 % run of one frame (one step an epoch) and a 100 % run then follow
        the same learning-rate path over their common step budget (with per-run epochs, the 1 % run of 200
        epochs decayed 8 times, to 0.43 x, while the 100 % run never did)."""
        c = self.config
        period = max(1, c.lr_step_epochs * full_epoch_steps)
        return [torch.optim.lr_scheduler.LambdaLR(opt, lambda e: c.lr_gamma ** ((e * steps_per_epoch) // period))
                for opt in optimizers]

    def trains_on(self, label_fraction: float) -> str:
        """``labelled`` for any fraction > 0; ``none`` at 0 (the untrained network is evaluated)."""
        return "labelled" if label_fraction > 0 else "none"

    @torch.no_grad()
    def predict(self, batch: dict[str, torch.Tensor], head: str | None = None) -> dict[str, torch.Tensor]:
        """``prob``: (B, H, W) float32 softmax probability of the navigable class at the input size
        (logits below input size are upsampled bilinearly first). ``head`` is not used."""
        logits = self.logits(batch)
        size = tuple(batch["rgb"].shape[-2:])
        if logits.shape[-2:] != size:
            logits = F.interpolate(logits, size=size, mode="bilinear", align_corners=False)
        return {"prob": torch.softmax(logits.float(), dim=1)[:, 1]}
