"""Numbers the paper reports (model-spec section 6), the anchors our results are put beside."""

from __future__ import annotations

# Domain adaptation KITTI -> ORFD, mIoU (mean, std) by method and label percent.
DOMAIN_ADAPTATION = {
    "sne": {0.0: (0.125, 0.009), 1.0: (0.253, 0.051), 30.0: (0.422, 0.109), 100.0: (0.673, 0.142)},
    "off": {0.0: (0.198, 0.023), 1.0: (0.463, 0.092), 30.0: (0.663, 0.102), 100.0: (0.684, 0.173)},
    "psv": {0.0: (0.762, 0.038), 1.0: (0.781, 0.092), 30.0: (0.788, 0.109), 100.0: (0.851, 0.132)},
}

# Ablation Net-I vs Net-II, percent: dataset -> head -> metric -> value.
ABLATION = {
    "kitti": {"net1": {"accuracy": 92.2, "precision": 89.3, "recall": 78.4, "f": 82.1, "iou": 70.7},
              "net2": {"accuracy": 93.9, "precision": 91.0, "recall": 78.5, "f": 83.6, "iou": 72.1}},
    "cityscapes": {"net1": {"accuracy": 82.3, "precision": 73.9, "recall": 72.6, "f": 72.9, "iou": 57.8},
                   "net2": {"accuracy": 84.3, "precision": 74.3, "recall": 75.7, "f": 73.2, "iou": 58.4}},
}

# The paper's inference speed of PSV-Net (E2 only), RTX 2080 Super.
PSV_FPS = 36.0
