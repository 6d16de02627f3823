"""The KITTI road devkit's bird's-eye-view lookup (``BirdsEyeView`` of ``transform2BEV.py``), exactly.

The grid is that of :mod:`psvdata.geometry.bev` (800 rows x 400 columns of 5 cm, row 0 the far edge
Z = 46 m, column 0 the left edge X = -10 m; cell centres at half cells), the homography the same
``(P2 R0 inv(Tr_cam_to_road))[:, [0, 2, 3]]``. What differs is the image pixel a cell takes: the devkit
treats the projected ``(u, v)`` as 1-based and truncates, so a cell takes pixel ``(floor(u) - 1,
floor(v) - 1)`` (0-based) and is valid when ``1 <= u <= W`` and ``1 <= v <= H``; cell centres are
computed in float32 as the devkit does. :func:`psvdata.geometry.bev.bev_pixel_map` rounds to the nearest
0-based pixel instead, 1-2 pixels right of and below the devkit's (measured on ``um_000000``: every
valid cell differs by 1 or 2 in column and in row). The benchmark server compares submissions with
ground truth made by the devkit, so submissions and ``psvnet evaluate``'s BEV scores use this lookup.
Cells whose centre projects behind the camera are invalid too (none within the default range).
"""

from __future__ import annotations

import numpy as np

from psvdata.geometry._checks import check_image_size
from psvdata.geometry.bev import BevPixelMap, road_homography

X_RANGE = (-10.0, 10.0)  # metres, lateral (devkit bev_xRange_minMax)
Z_RANGE = (6.0, 46.0)  # metres, forward (devkit bev_zRange_minMax)
RESOLUTION = 0.05  # metres per cell (devkit bev_res)


def devkit_pixel_map(P2: np.ndarray, R0_rect: np.ndarray, Tr_cam_to_road: np.ndarray, height: int, width: int,
                     ) -> BevPixelMap:
    """Image pixel of every BEV cell as the devkit's ``transform2BEV`` picks it (module docstring).

    Args:
        P2, R0_rect, Tr_cam_to_road: KITTI road calibration (3x4, 3x3, 3x4).
        height, width: image size in pixels.

    Returns:
        :class:`~psvdata.geometry.bev.BevPixelMap` of shape (800, 400), for
        :func:`psvdata.geometry.bev.to_bev`.
    """
    h, w = check_image_size(height, width)
    (x0, x1), (z0, z1), res = X_RANGE, Z_RANGE, RESOLUTION
    n_rows, n_cols = int(round((z1 - z0) / res)), int(round((x1 - x0) / res))
    xs = (x0 + res / 2 + res * np.arange(n_cols)).astype(np.float32).astype(np.float64)
    zs = (z1 - res / 2 - res * np.arange(n_rows)).astype(np.float32).astype(np.float64)
    X, Z = np.meshgrid(xs, zs)
    hom = road_homography(P2, R0_rect, Tr_cam_to_road)
    q = hom[:, 0, None, None] * X + hom[:, 1, None, None] * Z + hom[:, 2, None, None]
    front = q[2] > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = q[0] / q[2], q[1] / q[2]
        valid = front & (u >= 1) & (u <= w) & (v >= 1) & (v <= h)
    cols = np.where(valid, np.floor(np.where(valid, u, 1)) - 1, 0).astype(np.int64)
    rows = np.where(valid, np.floor(np.where(valid, v, 1)) - 1, 0).astype(np.int64)
    return BevPixelMap(rows=rows, cols=cols, valid=valid, image_size=(h, w))
