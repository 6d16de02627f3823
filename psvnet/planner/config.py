"""Typed configuration of the planner (``params.yaml`` section ``planner``); demo-profile defaults."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psvdata.errors import ConfigError


@dataclass(frozen=True)
class PlannerConfig:
    """Planner parameters.

    Attributes:
        n_primitives: number of constant-curvature arcs (odd keeps a straight one).
        max_curvature: largest |curvature| in 1/m; curvatures are ``linspace(-max, max, n)``
            (positive turns right).
        arc_length_m: length of every arc on the ground, metres.
        n_samples: points sampled per arc, evenly in arc length from ``arc_length_m / n_samples``.
        clearance_radius_m: SEDF saturation radius r, metres (see ``psvnet.planner.sedf``).
        min_clearance_m: a sampled point with less ground clearance than this makes the arc infeasible
            (half the vehicle width plus a margin; 0: only crossing a non-navigable pixel does).
        bottom_margin: fraction of the image rows at the bottom treated as unobserved, part of the blind zone
            in front of the vehicle (KITTI's road ground truth marks its last 4-5 of 375 rows non-road; a
            bonnet or border artefact there would otherwise block every arc).
        bev_resolution_m: cell size of the bird's-eye-view grid the clearance is measured on, metres.
        w_collision: weight w1 of the collision cost.
        w_target: weight w2 of the target cost.
        fx, fy, cx, cy: default intrinsics (pixels at ``image_size``) used when no calibration is given.
        image_size: (H, W) the default intrinsics refer to.
        camera_height_m: default camera height over the ground (used when the calib has no
            ``Tr_cam_to_road`` / ``camera_height_m``).
        camera_pitch_rad: default pitch, positive looking down.
    """

    n_primitives: int = 21
    max_curvature: float = 0.1
    arc_length_m: float = 15.0
    n_samples: int = 48
    clearance_radius_m: float = 2.0
    min_clearance_m: float = 1.1
    bev_resolution_m: float = 0.1
    bottom_margin: float = 0.02
    w_collision: float = 1.0
    w_target: float = 2.0
    fx: float = 721.5377
    fy: float = 721.5377
    cx: float = 609.5593
    cy: float = 172.854
    image_size: tuple[int, int] = (375, 1242)
    camera_height_m: float = 1.65
    camera_pitch_rad: float = 0.0

    def __post_init__(self) -> None:
        checks = [
            (self.n_primitives >= 1, "n_primitives must be >= 1"),
            (self.max_curvature >= 0, "max_curvature must be >= 0"),
            (self.arc_length_m > 0, "arc_length_m must be > 0"),
            (self.n_samples >= 2, "n_samples must be >= 2"),
            (self.clearance_radius_m > 0, "clearance_radius_m must be > 0"),
            (0 <= self.min_clearance_m <= self.clearance_radius_m,
             "min_clearance_m must lie in [0, clearance_radius_m] (the SEDF saturates at the radius)"),
            (self.bev_resolution_m > 0, "bev_resolution_m must be > 0"),
            (0 <= self.bottom_margin < 0.5, "bottom_margin must lie in [0, 0.5)"),
            (self.w_collision >= 0 and self.w_target >= 0, "weights must be >= 0"),
            (self.camera_height_m > 0, "camera_height_m must be > 0"),
            (len(self.image_size) == 2 and min(self.image_size) > 0, "image_size must be (H, W) > 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"planner: {message}")

    def default_K(self) -> np.ndarray:
        """(3, 3) default intrinsics at ``image_size``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])
