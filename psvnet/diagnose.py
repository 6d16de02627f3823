"""Diagnostics of a prediction over a split (``psvnet evaluate --diagnose``): does it follow the scene?

A self-supervised head can score a fair mIoU while predicting nearly the same region for every frame
(the prior's shape). Computed at the network input size, over the frames with a label:

- ``pairwise_iou_pred``: mean IoU between the predicted masks of every two different frames, beside
  ``pairwise_iou_gt``, the same figure for the GT masks: a prediction that follows the scene varies
  about as much as the truth does (1.0 = the same mask everywhere).
- ``net1_prior_overlap`` (methods with a Net-I and a prior, PSV-Net): mean IoU of Net-I's pseudo label
  with the prior's 0.5 region (1.0 = Net-I learnt nothing beyond its prior).
- ``stages`` (methods with :meth:`~psvnet.methods.base.Method.stage_masks`, PSV-Net): per stage from
  the input cues to Net-II's output, ``iou`` (mean per-frame IoU with the GT at the input size) and
  ``pairwise_iou``, so the stage where the scene's signal is lost shows (a stage whose pairwise IoU is far
  above the GT's predicts the same region for every frame).
- ``obstacles_in_prior_navigable``: the share of *obstacle* pixels inside the prior's 0.5 region that
  the evaluated head calls navigable; obstacle = GT non-navigable with a measured normal more than
  ``OBSTACLE_ANGLE_DEG`` from vertical (0, -1, 0) (:func:`psvnet.methods.psv.non_flat`: cars, walls,
  kerbs' faces; the surface normals show them, so a head that uses the normals should not call them
  navigable).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from psvdata.labels import IGNORE, NAVIGABLE, NON_NAVIGABLE
from psvnet.methods.base import Method
from psvnet.metrics import navigable
from psvnet.normal_cues import OBSTACLE_ANGLE_DEG, non_flat


def _iou(a: np.ndarray, b: np.ndarray) -> float | None:
    union = np.count_nonzero(a | b)
    return None if union == 0 else np.count_nonzero(a & b) / union


def mean_pairwise_iou(masks: list[np.ndarray]) -> float | None:
    """Mean IoU over all pairs of different masks (None for fewer than two or no defined pair)."""
    values = [v for i in range(len(masks)) for j in range(i + 1, len(masks))
              if (v := _iou(masks[i], masks[j])) is not None]
    return float(np.mean(values)) if values else None


class Diagnostics:
    """Accumulates one split's masks (see the module docstring); :meth:`result` reduces them."""

    def __init__(self, method: Method) -> None:
        self.method = method
        prior = getattr(method, "prior", None)
        self.prior_region = None if prior is None else navigable(prior.detach().cpu().numpy())
        self.pred: list[np.ndarray] = []
        self.gt: list[np.ndarray] = []
        self.overlap: list[float] = []
        self.obstacles = [0, 0]  # (predicted navigable, all)
        self.stages: dict[str, list[np.ndarray]] = {}

    @torch.no_grad()
    def add(self, batch: dict[str, torch.Tensor], prob: torch.Tensor) -> None:
        """One batch: its tensors at the input size and the evaluated head's (B, H, W) probability."""
        labels = batch["label"].cpu().numpy()
        keep = [i for i in range(labels.shape[0]) if (labels[i] != IGNORE).any()]
        pred = navigable(prob.detach().float().cpu().numpy())
        steep = non_flat(batch["normals"].float()).cpu().numpy()
        net1 = None
        if self.prior_region is not None and "net1" in self.method.heads:
            net1 = navigable(self.method.predict(batch, head="net1")["prob"].float().cpu().numpy())
        stages = {k: v.cpu().numpy() for k, v in self.method.stage_masks(batch).items()}
        for i in keep:
            for name, masks in stages.items():
                self.stages.setdefault(name, []).append(masks[i] & (labels[i] != IGNORE))
            self.pred.append(pred[i] & (labels[i] != IGNORE))
            self.gt.append(labels[i] == NAVIGABLE)
            if self.prior_region is None:
                continue
            if net1 is not None and (v := _iou(net1[i], self.prior_region)) is not None:
                self.overlap.append(v)
            obstacle = (labels[i] == NON_NAVIGABLE) & steep[i] & self.prior_region
            self.obstacles[0] += int(np.count_nonzero(obstacle & pred[i]))
            self.obstacles[1] += int(np.count_nonzero(obstacle))

    def stage_table(self) -> dict[str, dict[str, float | None]]:
        """``{stage: {"iou", "pairwise_iou"}}`` of :meth:`add`'s stage masks (see the module docstring)."""
        table = {}
        for name, masks in self.stages.items():
            ious = [v for m, g in zip(masks, self.gt, strict=True) if (v := _iou(m, g)) is not None]
            table[name] = {"iou": float(np.mean(ious)) if ious else None, "pairwise_iou": mean_pairwise_iou(masks)}
        return table

    def result(self) -> dict[str, Any]:
        """``pairwise_iou_pred``, ``pairwise_iou_gt``, ``net1_prior_overlap``, ``stages``,
        ``obstacles_in_prior_navigable``, ``n_obstacle_pixels``, ``n_frames`` (None where undefined)."""
        return {
            "stages": self.stage_table(),
            "pairwise_iou_pred": mean_pairwise_iou(self.pred),
            "pairwise_iou_gt": mean_pairwise_iou(self.gt),
            "net1_prior_overlap": float(np.mean(self.overlap)) if self.overlap else None,
            "obstacles_in_prior_navigable": self.obstacles[0] / self.obstacles[1] if self.obstacles[1] else None,
            "n_obstacle_pixels": self.obstacles[1], "n_frames": len(self.pred),
            "obstacle_angle_deg": OBSTACLE_ANGLE_DEG,
        }
