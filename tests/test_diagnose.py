"""``psvnet evaluate --diagnose``: does a prediction follow the scene (issue 17 item 6)."""

from __future__ import annotations

import numpy as np
import torch

from psvnet.diagnose import Diagnostics, mean_pairwise_iou
from psvnet.methods import build_method

SIZE = (24, 80)


def test_mean_pairwise_iou() -> None:
    a = np.zeros((4, 4), bool)
    a[2:] = True
    b = np.zeros((4, 4), bool)
    b[3:] = True
    assert mean_pairwise_iou([a, a, a]) == 1.0
    assert mean_pairwise_iou([a, b]) == 0.5 and mean_pairwise_iou([a]) is None


def test_a_scene_independent_prediction_is_told_apart_from_the_truth() -> None:
    prior = np.full(SIZE, 0.2, np.float32)
    prior[12:, 10:70] = 0.8
    method = build_method("psv", {"vertices": 8, "net1_base": 4, "net1_levels": 2, "net2_base": 2, "gcn_hidden": 8,
                                  "gcn_blocks": 1}, SIZE, prior).eval()
    label = torch.zeros((3, *SIZE), dtype=torch.int64)
    normals = torch.zeros((3, 3, *SIZE))
    normals[:, 1] = -1.0  # flat ground everywhere ...
    for k, left in enumerate((5, 25, 45)):
        label[k, 12:, left:left + 30] = 1  # ... the road moves from frame to frame
        normals[k, :, 12:, left + 30:] = torch.tensor([-0.7, 0.0, -0.7])[:, None, None]  # a wall right of it
    batch = {"normals": normals, "rgb": torch.zeros((3, 3, *SIZE)), "label": label,
             "has_label": torch.ones(3, dtype=torch.bool), "index": torch.arange(3)}
    diagnostics = Diagnostics(method)
    diagnostics.add(batch, torch.from_numpy(np.repeat(prior[None] > 0.5, 3, 0)).float())  # the prior, every time
    result = diagnostics.result()
    assert result["pairwise_iou_pred"] == 1.0 and result["pairwise_iou_gt"] < 0.5 and result["n_frames"] == 3
    assert 0.0 <= result["net1_prior_overlap"] <= 1.0
    # the walls inside the prior's region are predicted navigable by the prior: every one of them
    assert result["n_obstacle_pixels"] > 0 and result["obstacles_in_prior_navigable"] == 1.0
    truth = Diagnostics(method)
    truth.add(batch, (label == 1).float())
    assert truth.result()["pairwise_iou_pred"] == truth.result()["pairwise_iou_gt"]
    assert truth.result()["obstacles_in_prior_navigable"] == 0.0
