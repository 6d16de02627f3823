"""PSV-Net on real KITTI bytes: convert -> train (0% labels) -> predict, scored against a real road GT.

The real sample files hold no frame with both depth and GT, so Net-I trains on the three real frames
that have SNE-RoadSeg's densified depth (converted as split ``benchmark``), its prior is made from the
two real road GTs, Net-II reads RGB, and the prediction on the real training image um_000000 (RGB only)
is scored against that image's real GT.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from psvdata.convert import convert, make_config
from psvdata.io import read_png
from psvdata.labels import NAVIGABLE, decode_kitti_road_gt
from psvnet.metrics import confusion_counts, metrics_from_counts, navigable
from psvnet.predict import PredictConfig, predict
from psvnet.train import TrainConfig, train

SIZE = (48, 160)
TINY_PSV = {"vertices": 12, "net1_base": 4, "net1_levels": 2, "net2_base": 4, "gcn_hidden": 16, "gcn_blocks": 1,
            "net2_input": "rgb", "freeze_net1_at": 0.67}


@pytest.mark.slow
def test_psv_trains_and_predicts_on_real_kitti(real_data: Path, tmp_path: Path) -> None:
    road, extra = real_data / "kitti_road", real_data / "kitti_road_extra"
    testing = tmp_path / "kitti" / "testing"
    for sub in ("image_2", "calib", "depth_u16"):
        (testing / sub).mkdir(parents=True)
        for f in (road / "testing" / sub).iterdir():
            shutil.copy(f, testing / sub)
        for f in (extra / sub).iterdir():
            shutil.copy(f, testing / sub)
    cfg = make_config("kitti", {"depth_source": "depth_u16", "include_testing": True, "categories": ["um", "uu"]})
    result = convert("kitti", tmp_path / "kitti", tmp_path / "prepared", cfg, progress=False)
    assert result.counts == {"benchmark": 3}

    labels = [decode_kitti_road_gt(read_png(road / "training" / "gt_image_2" / f"um_road_00000{i}.png", mode="rgb"))
              for i in range(2)]
    # the prior excludes the scored frame's label (um_000000): it is made from um_000001's GT alone
    counts = cv2.resize((labels[1] == NAVIGABLE).astype(np.float32), SIZE[::-1], interpolation=cv2.INTER_AREA)
    prior = ((counts + 1.0) / (1 + 2.0)).astype(np.float32)  # the prior's smoothing, a = 1
    np.save(tmp_path / "prior.npy", prior)
    prior_mask = navigable(cv2.resize(prior, labels[0].shape[::-1], interpolation=cv2.INTER_LINEAR))
    prior_iou = float(metrics_from_counts(confusion_counts(prior_mask, labels[0]))["iou"])

    run = tmp_path / "run"
    history = train(TrainConfig(prepared=str(tmp_path / "prepared"), out=str(run), prior=str(tmp_path / "prior.npy"),
                                split="benchmark", steps=None, epochs=3, batch_size=3, input_size=SIZE, labels=0.0,
                                params=TINY_PSV, monitor_frames=0)).history
    assert len(history) == 3 and all(np.isfinite(row["loss"]) for row in history)
    assert history[0]["kl"] >= 0 and np.isfinite(history[0]["recon"])

    images = tmp_path / "images"
    images.mkdir()
    shutil.copy(road / "training" / "image_2" / "um_000000.png", images)
    written = predict(PredictConfig(checkpoint=str(run / "model.pt"), input=str(images), out=str(tmp_path / "pred")))
    mask = read_png(written[0], mode="gray") > 0
    assert mask.shape == labels[0].shape
    iou = float(metrics_from_counts(confusion_counts(mask, labels[0]))["iou"])
    # the prior alone is the trivial reference a prediction must beat (issue 11 item 8)
    print(f"real um_000000: IoU {iou:.3f} against its GT; the prior alone {prior_iou:.3f}")
    assert iou > prior_iou, (iou, prior_iou)
    assert not mask[: mask.shape[0] // 3].any()  # nothing navigable in the sky band
