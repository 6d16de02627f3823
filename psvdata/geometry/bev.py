"""KITTI road bird's-eye view (BEV), the official benchmark's metric space (data-spec section 1).

The road plane ``Y_road = 0`` of the road frame maps to image_2 by the homography
``H = (P2 @ R0(4x4) @ inv(Tr_cam_to_road(4x4)))[:, [0, 2, 3]]`` acting on ``(X, Z, 1)``.

Grid (as the KITTI road devkit's ``BirdsEyeView``): cells of ``res`` metres, cell centres at
``X = x_min + res (c + 1/2)`` for column ``c`` (X left -> right) and ``Z = z_max - res (r + 1/2)`` for row
``r``: **row 0 is the far edge** (Z close to 46 m), the last row the near edge (Z close to 6 m), so the
BEV reads like a map with the car at the bottom. The default grid is 800 rows x 400 columns.

Decision: each cell takes the *nearest* image pixel of its projected centre, ``col = floor(u + 0.5)``,
``row = floor(v + 0.5)`` with 0-based pixel centres at integers, as in the projection rule. (The devkit
truncates 1-based coordinates, which shifts by up to one pixel.) Cells whose centre projects behind
the camera or outside the image are invalid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psvdata.geometry._checks import as_matrix, check_image_size, pad44


@dataclass(frozen=True)
class BevPixelMap:
    """Nearest image pixel of every BEV cell.

    Attributes:
        rows, cols: (Hb, Wb) int64 image row / column of each cell (0 where invalid).
        valid: (Hb, Wb) bool, False where the cell centre falls outside the image or behind the camera.
        image_size: (H, W) of the image the map was built for.
    """

    rows: np.ndarray
    cols: np.ndarray
    valid: np.ndarray
    image_size: tuple[int, int]


def road_homography(P2: np.ndarray, R0_rect: np.ndarray, Tr_cam_to_road: np.ndarray) -> np.ndarray:
    """(3,3) homography mapping road-plane ``(X, Z, 1)`` (metres) to homogeneous image_2 pixels."""
    p2 = as_matrix(P2, "P2", ((3, 4),))
    r0 = as_matrix(R0_rect, "R0_rect", ((3, 3), (4, 4)))
    tr = as_matrix(Tr_cam_to_road, "Tr_cam_to_road", ((3, 4), (4, 4)))
    full = p2 @ pad44(r0) @ np.linalg.inv(pad44(tr))
    return full[:, [0, 2, 3]]


def bev_pixel_map(
    P2: np.ndarray,
    R0_rect: np.ndarray,
    Tr_cam_to_road: np.ndarray,
    height: int,
    width: int,
    *,
    x_range: tuple[float, float] = (-10.0, 10.0),
    z_range: tuple[float, float] = (6.0, 46.0),
    res: float = 0.05,
) -> BevPixelMap:
    """Nearest image pixel of every BEV cell (orientation in the module docstring).

    Args:
        P2, R0_rect, Tr_cam_to_road: KITTI road calibration (3x4, 3x3, 3x4).
        height, width: image size in pixels.
        x_range, z_range: BEV extent in metres (lateral X, forward Z).
        res: cell size in metres.

    Returns:
        :class:`BevPixelMap` of shape ``(round((z1 - z0) / res), round((x1 - x0) / res))``, (800, 400)
        by default.
    """
    h, w = check_image_size(height, width)
    (x0, x1), (z0, z1) = x_range, z_range
    if not (res > 0 and x1 > x0 and z1 > z0):
        raise ValueError(f"BEV grid: expected res > 0 and increasing ranges, got res={res}, x={x_range}, z={z_range}")
    n_rows, n_cols = int(round((z1 - z0) / res)), int(round((x1 - x0) / res))
    hom = road_homography(P2, R0_rect, Tr_cam_to_road)
    xs = x0 + res * (np.arange(n_cols) + 0.5)
    zs = z1 - res * (np.arange(n_rows) + 0.5)
    X, Z = np.meshgrid(xs, zs)  # (n_rows, n_cols)
    q = hom[:, 0, None, None] * X + hom[:, 1, None, None] * Z + hom[:, 2, None, None]
    front = q[2] > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        cols = np.floor(q[0] / q[2] + 0.5)
        rows = np.floor(q[1] / q[2] + 0.5)
    valid = front & (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    rows = np.where(valid, rows, 0).astype(np.int64)
    cols = np.where(valid, cols, 0).astype(np.int64)
    return BevPixelMap(rows=rows, cols=cols, valid=valid, image_size=(h, w))


def to_bev(array: np.ndarray, pixel_map: BevPixelMap, *, fill: float = 0) -> np.ndarray:
    """Sample an image-space array into the BEV grid (nearest pixel per cell).

    Args:
        array: (H,W) or (H,W,C) array of the image size the map was built for.
        pixel_map: from :func:`bev_pixel_map`.
        fill: value of invalid cells.

    Returns:
        (Hb,Wb) or (Hb,Wb,C) array of the input dtype.
    """
    a = np.asarray(array)
    if a.ndim not in (2, 3) or a.shape[:2] != pixel_map.image_size:
        raise ValueError(
            f"to_bev: expected an array of shape {pixel_map.image_size} or {pixel_map.image_size + ('C',)}, "
            f"got {a.shape}"
        )
    out = a[pixel_map.rows, pixel_map.cols]
    out[~pixel_map.valid] = fill
    return out
