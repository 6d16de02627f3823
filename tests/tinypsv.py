"""A tiny seeded, untrained PSV-Net saved as a real checkpoint (``psvnet.checkpoint``), for the API and
export tests, and the analytic ground-plane depth it is fed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from psvnet.checkpoint import save_checkpoint
from psvnet.methods import build_method

TINY = {"vertices": 12, "net1_base": 4, "net1_levels": 2, "net2_base": 4, "gcn_hidden": 16, "gcn_blocks": 1}


def tiny_prior(size: tuple[int, int]) -> np.ndarray:
    """(H, W) float32 prior: 0.9 in the lower middle, 0.1 elsewhere."""
    h, w = size
    prior = np.full(size, 0.1, np.float32)
    prior[h // 2:, w // 5: 4 * w // 5] = 0.9
    return prior


def write_tiny_psv(path: Path, size: tuple[int, int] = (32, 96), *, dataset: str = "kitti", seed: int = 0,
                   params: dict[str, Any] | None = None, **extra: Any) -> Path:
    """Build PSV-Net with seeded random weights at ``size`` and save it as a training run would."""
    torch.manual_seed(seed)
    method_params = {**TINY, **(params or {})}
    method = build_method("psv", method_params, size, tiny_prior(size))
    save_checkpoint(path, {
        "method": "psv", "method_params": method_params, "input_size": list(size), "prior": tiny_prior(size),
        "train_config": {}, "dataset": dataset, "label_fraction": 0.0, "epoch": 0,
        "state_dict": method.state_dict(), **extra,
    })
    return path


def ground_depth(size: tuple[int, int], K: np.ndarray, height: float = 1.6, far: float = 30.0) -> np.ndarray:
    """(H, W) float32 Z-depth of a flat ground ``height`` m below a level camera, capped at ``far`` m
    (a wall): ``Z = min(height * fy / (v - cy), far)``."""
    h, w = size
    v = np.arange(h, dtype=np.float64)[:, None] - K[1, 2]
    with np.errstate(divide="ignore"):
        z = np.where(v > 0, height * K[1, 1] / np.maximum(v, 1e-9), far)
    return np.broadcast_to(np.minimum(z, far), (h, w)).astype(np.float32).copy()
