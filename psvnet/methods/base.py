"""The one interface every trainable method (PSV-Net, SNE-RoadSeg, OFF-Net) implements, so that
training, checkpoints, inference, evaluation and DDP treat them alike."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn


class Method(nn.Module):
    """A trainable navigable-space segmentation method.

    Subclasses set ``name`` (the registry key) and ``Config`` (a frozen dataclass of their
    hyper-parameters, demo-profile defaults) and implement the methods below. Their capabilities are
    class members, read without building a network: ``heads`` (the sub-networks :meth:`predict`
    accepts, empty for one), ``default_head`` (the one it runs when none is given) and
    ``renders_polyline`` (it returns a ``polyline`` and implements :meth:`render`). Batches are dicts as
    produced by :class:`psvnet.data.PreparedDataset` (``normals``, ``rgb``, ``label``, ``has_label``).

    Args:
        config: an instance of ``Config``.
        input_size: network input (H, W) in pixels.
        prior: optional (H, W) float32 per-pixel navigable probability at ``input_size`` (Net-I prior).
    """

    name: ClassVar[str]
    Config: ClassVar[type]
    heads: ClassVar[tuple[str, ...]] = ()
    default_head: ClassVar[str | None] = None
    renders_polyline: ClassVar[bool] = False
    params_from: ClassVar[str | None] = None  # a method whose params sections this one's extend

    def __init__(self, config: Any, input_size: tuple[int, int], prior: np.ndarray | None = None) -> None:
        super().__init__()
        self.config = config
        self.input_size = (int(input_size[0]), int(input_size[1]))

    def forward(self, batch: dict[str, torch.Tensor], epoch: int) -> dict[str, torch.Tensor]:
        """Training losses for one batch; key ``loss`` is the total to back-propagate."""
        raise NotImplementedError

    def make_optimizers(self) -> list[torch.optim.Optimizer]:
        """Optimisers over this method's parameters (the paper's settings from ``config``)."""
        raise NotImplementedError

    def make_schedulers(self, optimizers: list[torch.optim.Optimizer], epochs: int = 1, steps_per_epoch: int = 1,
                        full_epoch_steps: int = 1) -> list[Any]:
        """Learning-rate schedulers, stepped once per epoch (default none). ``epochs``: the run's epochs;
        ``steps_per_epoch``: optimiser steps of one epoch of this run; ``full_epoch_steps``: those of one epoch of
        the whole training pool (every frame labelled), so a schedule can be defined in optimiser steps whatever
        the label fraction."""
        return []

    def on_epoch_start(self, epoch: int, epochs: int) -> None:
        """Hook for per-epoch state: freezing, temperature schedules (0-based ``epoch`` of ``epochs``)."""

    def schedule_warnings(self, epochs: int, steps_per_epoch: int) -> list[str]:
        """Warnings about a schedule too short for this method (printed and recorded by training)."""
        return []

    @property
    def initialisation(self) -> str:
        """How the weights start: ``from scratch`` or e.g. ``ImageNet-initialised from <file>``."""
        return "from scratch"

    def trains_on(self, label_fraction: float) -> str:
        """``"all"`` (uses unlabelled frames too), ``"labelled"`` (labelled subset only) or
        ``"none"`` (nothing to train at this fraction: the untrained network is evaluated)."""
        return "all"

    def required_inputs(self, head: str | None = None) -> tuple[str, ...]:
        """Batch keys :meth:`predict` reads for ``head`` (image folders must provide them)."""
        return ("rgb", "normals")

    def stage_masks(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """(B, H, W) bool navigable masks of the method's intermediate stages, input to output, for
        :mod:`psvnet.diagnose`'s per-stage table (default none: a one-stage method)."""
        return {}

    def render(self, polyline: torch.Tensor, hard: bool = False, size: tuple[int, int] | None = None) -> torch.Tensor:
        """(B, T, 2) polylines in pixels of ``size`` (default the input size) -> (B, H, W) navigable
        region; only methods with ``renders_polyline``."""
        raise NotImplementedError(f"method {self.name!r} predicts no polyline")

    @torch.no_grad()
    def predict(self, batch: dict[str, torch.Tensor], head: str | None = None) -> dict[str, torch.Tensor]:
        """Inference. Returns ``prob`` (B, H, W) float32 navigable probability at the input size;
        PSV-Net adds ``polyline`` (B, T, 2) vertex (x, y) pixel coordinates. ``head`` selects a
        sub-network where a method has several (PSV-Net: ``"net2"`` default, ``"net1"``)."""
        raise NotImplementedError
