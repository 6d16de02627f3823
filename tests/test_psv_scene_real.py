"""The barrier cue of "PSV-Net, ours" on the one real KITTI frame with LiDAR and road GT (um_000000).

Deterministic (no training): the frame is converted with the project's defaults (velodyne, linear
densification, SNE), brought to the demo input size, and the barrier region is computed with a prior made
from the *other* real road GT (um_000001), never the scored frame's. Measured when written (64x208):
recall of the GT road 0.98 (floor 0.2) / 0.905 (floor 0.5); IoU 0.520 / 0.818 against the prior's 0.776.
The real kerb is flush on one side (tram tracks), so with the adopted floor 0.2 the region runs over the
flat verge to the prior's faint outline; where the floor bounds it (0.5) it beats the prior.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from psvdata.convert import convert, make_config
from psvdata.io import read_png
from psvdata.labels import IGNORE, NAVIGABLE, decode_kitti_road_gt
from psvnet.data import PreparedDataset
from psvnet.methods.psv import barrier_region, column_runs
from psvnet.metrics import navigable

SIZE = (64, 208)


def _iou(a: np.ndarray, b: np.ndarray, valid: np.ndarray) -> float:
    return float((a & b & valid).sum() / ((a | b) & valid).sum())


def test_the_barrier_cue_on_the_real_lidar_frame(real_data: Path, tmp_path: Path) -> None:
    cfg = make_config("kitti", {"test_fraction": 0.0, "jobs": 1})
    convert("kitti", real_data / "kitti_road_lidar", tmp_path / "prepared", cfg, progress=False)
    sample = PreparedDataset(tmp_path / "prepared", "train", SIZE)[0]
    label = sample["label"].numpy()
    gt, valid = label == NAVIGABLE, label != IGNORE
    other = decode_kitti_road_gt(read_png(real_data / "kitti_road" / "training" / "gt_image_2" / "um_road_000001.png",
                                          mode="rgb"))
    counts = cv2.resize((other == NAVIGABLE).astype(np.float32), SIZE[::-1], interpolation=cv2.INTER_AREA)
    prior = torch.from_numpy(((counts + 1.0) / 3.0).astype(np.float32))  # the prior's smoothing, a = 1, n = 1
    prior_iou = _iou(navigable(prior.numpy()), gt, valid)
    low = column_runs(barrier_region(sample["normals"][None], prior, floor=0.2, dilate=1))[0].numpy()
    high = column_runs(barrier_region(sample["normals"][None], prior, floor=0.5, dilate=1))[0].numpy()
    assert not (low & (prior.numpy() < 0.2)).any() and not (high & (prior.numpy() < 0.5)).any()
    assert (low & gt).sum() / gt.sum() > 0.95  # no barrier fires inside the real road: it is not cut
    assert (high & gt).sum() / gt.sum() > 0.88
    assert _iou(high, gt, valid) > prior_iou + 0.03  # bounded by the floor, the cue follows the real road
    # "PSV-Net, ours" adds a colour barrier and drops the floor: on the real frame it cuts no road either, and
    # its region is no larger than the normals' alone (the flush left edge is a grey-on-grey one, so the
    # chromaticity cannot close it: measured IoU 0.529 against 0.520)
    coloured = column_runs(barrier_region(sample["normals"][None], prior, floor=0.0, dilate=1,
                                          rgb=sample["rgb"][None], colour=0.03))[0].numpy()
    assert (coloured & gt).sum() / gt.sum() > 0.95 and coloured.sum() <= low.sum()
    assert _iou(coloured, gt, valid) >= _iou(low, gt, valid)
