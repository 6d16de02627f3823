"""What the surface normals alone say about a pixel, no training: measured or not, flat ground or not.

Shared by PSV-Net (:mod:`psvnet.methods.psv`: Net-I's masked likelihood, the barrier region) and the per-stage
diagnostics of every evaluation (:mod:`psvnet.diagnose`), so evaluating a baseline does not depend on PSV-Net's code.
"""

from __future__ import annotations

import math

import torch

OBSTACLE_ANGLE_DEG = 20.0  # a measured normal this far from vertical is an obstacle's (cars, walls, kerb faces)


def observed_normals(normals: torch.Tensor, tol: float = 1e-3) -> torch.Tensor:
    """(B, 1, H, W) float mask of measured normals: SNE writes exactly (0, 0, -1) where depth is
    missing (above the LiDAR's top row, holes), and those pixels carry no evidence for Net-I;
    without this mask the VAE's most salient binary split is "measured vs missing", not road."""
    missing = (normals - normals.new_tensor([0.0, 0.0, -1.0]).view(1, 3, 1, 1)).abs().amax(1, keepdim=True) <= tol
    return (~missing).float()


def non_flat(normals: torch.Tensor, angle_deg: float = OBSTACLE_ANGLE_DEG) -> torch.Tensor:
    """(B, H, W) bool: measured normals more than ``angle_deg`` from vertical (0, -1, 0), the pixels
    the geometry alone shows to be no ground (missing-depth pixels are not counted)."""
    measured = observed_normals(normals)[:, 0].bool()
    return measured & (-normals[:, 1] < math.cos(math.radians(angle_deg)))
