"""OFF-Net behind the :class:`~psvnet.methods.base.Method` interface (registry name ``off``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F

from psvnet.methods.pixelwise import PixelwiseConfig, PixelwiseMethod
from psvnet.models.off.mit import load_mit_weights
from psvnet.models.off.offnet import OFFNet


@dataclass(frozen=True)
class OFFConfig(PixelwiseConfig):
    """OFF-Net hyper-parameters (``train.off`` in ``params.yaml``); defaults are the demo profile.

    Paper profile: ``variant: b2`` (24.7 M parameters with the 256-channel head), trained from
    scratch as the released OFF-Net code does (``pretrained: null``), SGD lr 1e-3, momentum 0.9,
    weight decay 5e-4, lr x 0.9 every 25 epochs (the defaults but the demo's tuned lr 3e-3).

    Attributes:
        variant: Mix Transformer variant (``b0``, ``b1``, ``b2``); demo b0 (3.7 M parameters).
        pretrained: path of a local MiT ImageNet weights file of that variant (NVlabs ``mit_b*.pth``,
            HuggingFace or mmsegmentation layout, see :func:`~psvnet.models.off.mit.load_mit_weights`),
            or None (from scratch); loaded at the start of training, see :class:`OFFNetMethod`.
        embed_dim: all-MLP head width (256).
        drop_path_rate: encoder stochastic depth (SegFormer's 0.1).
        rgb_norm, lr, momentum, weight_decay, lr_step_epochs, lr_gamma: see :class:`PixelwiseConfig`.
    """

    variant: Literal["b0", "b1", "b2"] = "b0"
    embed_dim: int = 256
    drop_path_rate: float = 0.1


class OFFNetMethod(PixelwiseMethod):
    """OFF-Net: shared MiT stage 1, sigmoid-gated RGB/normal fusion, stages 2-4, all-MLP head.

    Logits are at 1/4 resolution; training uses cross-entropy against the label downsampled to that
    size by nearest neighbour; ``predict`` upsamples the logits bilinearly to the input size.

    ImageNet weights (``pretrained``) go into the encoder (all four stages; stage 1 is the one shared
    by RGB and normals), the gate and head keep their initialisation. As for SNE-RoadSeg,
    :meth:`load_pretrained` runs from :meth:`on_epoch_start` at epoch 0, so a trained checkpoint
    rebuilds without the weights file, and a network that is never trained (label fraction 0)
    keeps its random init.
    """

    name = "off"
    Config = OFFConfig

    def __init__(self, config: OFFConfig, input_size: tuple[int, int], prior: np.ndarray | None = None) -> None:
        super().__init__(config, input_size, prior)
        self.net = OFFNet(variant=config.variant, num_classes=2, embed_dim=config.embed_dim,
                          drop_path_rate=config.drop_path_rate)
        self.pretrained_loaded = False
        weights = f"ImageNet weights from {config.pretrained} at epoch 0" if config.pretrained else "from scratch"
        self._announce(f"OFF-Net MiT-{config.variant} ({weights})")

    def load_pretrained(self) -> None:
        """Load the configured local MiT weights file into the encoder (once).

        Raises:
            DataError: the file is missing, in no known layout, or not the configured variant.
        """
        if self.config.pretrained is None or self.pretrained_loaded:
            return
        layout = load_mit_weights(self.net.encoder, self.config.pretrained)
        self.pretrained_loaded = True
        print(f"off: loaded ImageNet weights ({layout} layout) from {self.config.pretrained} into the encoder")


    def target(self, label: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """(B, H, W) label -> (B, h, w) by nearest-neighbour downsampling to the 1/4-size logits."""
        if label.shape[-2:] == size:
            return label
        return F.interpolate(label[:, None].float(), size=size, mode="nearest")[:, 0].long()
