"""PSV-Net on real KITTI bytes: convert -> train (0% labels) -> predict, scored against a real road GT.

The real sample files hold no frame with both depth and GT, so Net-I trains on the three real frames
that have SNE-RoadSeg's densified depth (converted as split ``benchmark``), its prior is made from the
two real road GTs, Net-II reads RGB, and the prediction on the real training image um_000000 (RGB only)
is scored against that image's real GT, and against two trivial references: the prior alone and the lower two
thirds of the image.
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
# Thresholds from the distribution over training seeds 0-7 (evals/probes/psv_real_seeds.json, written by
# tools/measure_psv_real.py; 1 thread): IoU 0.699 .. 0.824 (mean 0.804), the prior alone 0.820, the lower two
# thirds of the image 0.201, IoU minus that 0.498 .. 0.623. Each floor sits 0.1 below the measured minimum
# (machines differ in float rounding). Three unlabelled frames do not make PSV-Net beat its prior here (mean
# 0.804 vs 0.820, as the evidence models on this frame: README): the test guards the real-bytes path, not that
# claim, so a breakage (garbage normals, an empty or flipped mask) fails it, and run-to-run noise does not.
LOWER_IOU_FLOOR = 0.60
MARGIN_OVER_FRAME_BLIND = 0.40
TINY_PSV = {"vertices": 12, "net1_base": 4, "net1_levels": 2, "net2_base": 4, "gcn_hidden": 16, "gcn_blocks": 1,
            "net2_input": "rgb", "freeze_net1_at": 0.67}


EPOCHS = 24  # one step an epoch (3 frames, batch 3): Net-I trains 16 steps, then Net-II 8


def train_and_score(real_data: Path, folder: Path, seed: int) -> dict[str, float]:
    """Convert the three real depth frames, train PSV-Net at 0 % labels (``seed``), predict on the real RGB of
    um_000000 and score it against its GT; returns the IoU of the prediction, of the prior alone and of the
    lower two thirds of the image (a frame-blind reference), and the share of the sky band marked navigable."""
    road, extra = real_data / "kitti_road", real_data / "kitti_road_extra"
    testing = folder / "kitti" / "testing"
    for sub in ("image_2", "calib", "depth_u16"):
        (testing / sub).mkdir(parents=True)
        for f in (road / "testing" / sub).iterdir():
            shutil.copy(f, testing / sub)
        for f in (extra / sub).iterdir():
            shutil.copy(f, testing / sub)
    cfg = make_config("kitti", {"depth_source": "depth_u16", "include_testing": True, "categories": ["um", "uu"]})
    result = convert("kitti", folder / "kitti", folder / "prepared", cfg, progress=False)
    assert result.counts == {"benchmark": 3}

    labels = [decode_kitti_road_gt(read_png(road / "training" / "gt_image_2" / f"um_road_00000{i}.png", mode="rgb"))
              for i in range(2)]
    # the prior excludes the scored frame's label (um_000000): it is made from um_000001's GT alone
    counts = cv2.resize((labels[1] == NAVIGABLE).astype(np.float32), SIZE[::-1], interpolation=cv2.INTER_AREA)
    prior = ((counts + 1.0) / (1 + 2.0)).astype(np.float32)  # the prior's smoothing, a = 1
    np.save(folder / "prior.npy", prior)
    prior_mask = navigable(cv2.resize(prior, labels[0].shape[::-1], interpolation=cv2.INTER_LINEAR))

    run = folder / "run"
    history = train(TrainConfig(prepared=str(folder / "prepared"), out=str(run), prior=str(folder / "prior.npy"),
                                split="benchmark", steps=None, epochs=EPOCHS, batch_size=3, input_size=SIZE,
                                labels=0.0, params=TINY_PSV, monitor_frames=0, seed=seed)).history
    assert len(history) == EPOCHS and all(np.isfinite(row["loss"]) for row in history)
    assert history[0]["kl"] >= 0 and np.isfinite(history[0]["recon"])

    images = folder / "images"
    images.mkdir()
    shutil.copy(road / "training" / "image_2" / "um_000000.png", images)
    written = predict(PredictConfig(checkpoint=str(run / "model.pt"), input=str(images), out=str(folder / "pred")))
    mask = read_png(written[0], mode="gray") > 0
    assert mask.shape == labels[0].shape
    lower = np.zeros_like(mask)
    lower[mask.shape[0] // 3:] = True

    def iou(m: np.ndarray) -> float:
        return float(metrics_from_counts(confusion_counts(m, labels[0]))["iou"])

    return {"iou": iou(mask), "prior_iou": iou(prior_mask), "lower_iou": iou(lower),
            "sky_navigable": float(mask[: mask.shape[0] // 3].mean())}


@pytest.mark.slow
def test_psv_trains_and_predicts_on_real_kitti(real_data: Path, tmp_path: Path) -> None:
    scores = train_and_score(real_data, tmp_path, seed=0)
    print("real um_000000: " + ", ".join(f"{k} {v:.3f}" for k, v in scores.items()))
    assert scores["iou"] > LOWER_IOU_FLOOR, scores
    assert scores["iou"] > scores["lower_iou"] + MARGIN_OVER_FRAME_BLIND, scores
    assert scores["sky_navigable"] == 0.0, scores  # nothing navigable in the sky band
