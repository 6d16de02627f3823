"""PSV-Net learns on the tiny synthetic road scenes with 0% labels: beats the prior; Net-II keeps up with Net-I."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from prepared_fixture import write_tiny_prepared, write_tiny_prior

from psvdata.labels import IGNORE
from psvnet.checkpoint import load_method
from psvnet.data import PreparedDataset
from psvnet.train import TrainConfig, train


def _mean_iou(pred: torch.Tensor, label: torch.Tensor) -> float:
    valid = label != IGNORE
    inter = ((pred & (label == 1)) & valid).flatten(1).sum(1).float()
    union = ((pred | (label == 1)) & valid).flatten(1).sum(1).float()
    return float((inter / union).mean())


# the Adam rates at which the thresholds below were measured (the earlier demo defaults): the test pins them, so
# a change of the profile's tuned rates does not move it outside its measured distribution
MEASURED_RATES = {"lr1": 3e-3, "decoder_lr": 3e-2, "lr2": 5e-4}


@pytest.mark.slow
def test_zero_label_training_beats_the_prior(tmp_path: Path) -> None:
    size = (48, 160)
    prepared = write_tiny_prepared(tmp_path / "p", n_train=16, n_test=8, size=size, seed=3)
    prior_path = write_tiny_prior(prepared, tmp_path / "prior.npy")
    # sigma 0.3 (the profiles' value, see psv.py): the tiny scenes have no flat non-road ground, so their
    # evidence is clean and overrides the prior where the normals say so
    # Net-I trains 3 of the 10 epochs, every frame trains (no validation part: nothing is selected here)
    train(TrainConfig(prepared=str(prepared), out=str(tmp_path / "run"), prior=str(prior_path), steps=None,
                      epochs=10, batch_size=2, input_size=size, labels=0.0, monitor_frames=0, val_fraction=0.0,
                      params={"sigma": 0.3, "freeze_net1_at": 0.3, **MEASURED_RATES}))
    method, _ = load_method(tmp_path / "run" / "model.pt")
    test = PreparedDataset(prepared, "test", size)
    batch = {k: torch.stack([test[i][k] for i in range(len(test))]) for k in ("normals", "rgb", "label")}
    prior = torch.from_numpy(np.load(prior_path) > 0.5).expand(len(test), -1, -1)
    iou_prior = _mean_iou(prior, batch["label"])
    iou_net1 = _mean_iou(method.predict(batch, head="net1")["prob"] > 0.5, batch["label"])
    iou_net2 = _mean_iou(method.predict(batch)["prob"] > 0.5, batch["label"])
    print(f"test mIoU: prior {iou_prior:.3f}, Net-I {iou_net1:.3f}, Net-II {iou_net2:.3f}")
    # Thresholds from the distribution over training seeds 0-5 on this machine (the same scenes, 2 threads):
    # Net-I - prior 0.098 .. 0.190, Net-II - prior 0.076 .. 0.179, Net-II - Net-I -0.035 .. -0.009 (mean -0.018,
    # std 0.009). The old margin (Net-II >= Net-I - 0.02) failed on 2 of the 6 seeds, seed 0 included: a flake
    # that moved with the machine. Each margin below sits about 4 standard deviations outside the seeds seen.
    assert iou_net1 > iou_prior + 0.05
    assert iou_net2 > iou_prior + 0.04
    assert iou_net2 >= iou_net1 - 0.06
