"""SNE-RoadSeg behind the :class:`~psvnet.methods.base.Method` interface (registry name ``sne``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from psvnet.methods.pixelwise import PixelwiseConfig, PixelwiseMethod
from psvnet.models.sne.resnet import load_torchvision_weights
from psvnet.models.sne.sne_roadseg import SNERoadSeg


@dataclass(frozen=True)
class SNEConfig(PixelwiseConfig):
    """SNE-RoadSeg hyper-parameters (``train.sne`` in ``params.yaml``); defaults are the demo profile.

    Paper profile: ``depth: 152`` (201 M parameters), ``pretrained``: a local torchvision
    ``resnet152`` ImageNet file if you have one (the paper used ImageNet weights; never downloaded),
    SGD lr 1e-3, momentum 0.9, weight decay 5e-4, lr x 0.9 every 25 epochs (the defaults below but the demo's
    tuned lr 3e-3).

    Attributes:
        depth: ResNet depth of both encoders (18, 34, 50, 101, 152); demo 18 (28.4 M parameters).
        pretrained: path of a local torchvision-format ResNet weights file of that depth (see
            :func:`~psvnet.models.sne.resnet.load_torchvision_weights`), or None (from scratch);
            loaded into both encoders at the start of training, see :class:`SNERoadSegMethod`.
        rgb_norm, lr, momentum, weight_decay, lr_step_epochs, lr_gamma: see :class:`PixelwiseConfig`.
    """

    depth: Literal[18, 34, 50, 101, 152] = 18


class SNERoadSegMethod(PixelwiseMethod):
    """SNE-RoadSeg: RGB + normal ResNet encoders with sum fusion, UNet++ decoder, full-size logits.

    Cross-entropy against the full-size label; trains on the labelled subset only.

    ImageNet weights (``pretrained``) are loaded into both encoders by :meth:`load_pretrained`; the
    normals encoder gets the very same weights as the RGB one, first convolution included, as the
    published code does for surface normals (``RoadSeg(use_sne=True)`` builds its "another" encoder
    from a second ImageNet torchvision ResNet, unchanged; only a 1-channel depth input gets the
    channel mean of ``conv1`` there). :meth:`on_epoch_start` calls it at the start of epoch 0
    (**decision**): rebuilding a trained checkpoint (``load_method``, ``--resume``) then never needs
    the weights file, and its stored weights are what count. A network that is never trained
    (label fraction 0) keeps its random init.
    """

    name = "sne"
    Config = SNEConfig

    def __init__(self, config: SNEConfig, input_size: tuple[int, int], prior: np.ndarray | None = None) -> None:
        super().__init__(config, input_size, prior)
        self.net = SNERoadSeg(depth=config.depth, num_classes=2)
        self.pretrained_loaded = False
        weights = f"ImageNet weights from {config.pretrained} at epoch 0" if config.pretrained else "from scratch"
        self._announce(f"SNE-RoadSeg ResNet-{config.depth} ({weights})")

    def load_pretrained(self) -> None:
        """Load the configured local torchvision-format weights file into both encoders (once).

        Raises:
            DataError: the file is missing or does not match the configured depth.
        """
        if self.config.pretrained is None or self.pretrained_loaded:
            return
        load_torchvision_weights(self.net.encoder_rgb, self.config.pretrained)
        self.net.encoder_normal.load_state_dict(self.net.encoder_rgb.state_dict())  # a copy, not shared
        self.pretrained_loaded = True
        print(f"sne: loaded ImageNet weights from {self.config.pretrained} into both encoders")

