"""Scaled Euclidean Distance Field (SEDF) of a binary navigable mask, measured on the ground plane.

Decision (the paper never published its scaling): a distance transform taken in image pixels is not a
clearance (a pixel spans millimetres near the bottom and decimetres near the horizon, and road edges
converge to the vanishing point), so the SEDF is metric::

    sedf = min(D, r) / r   in [0, 1]

where D is the Euclidean distance on the ground plane, in metres, from a navigable point to the nearest
non-navigable one, and r the clearance radius (metres): 1 means "at least r metres of clearance".
D is computed on a bird's-eye-view grid (:class:`BevGrid`, ``res`` metres per cell) of the planning
area: each cell takes the mask at the pixel its ground point projects to (bilinear, and navigable only
when all four neighbouring pixels are: conservative); ground outside the image takes its value from the
memory of earlier frames where known (:meth:`GroundSedf.carry`, the receding-horizon run), else it is
extrapolated on the ground: the blind zone in front of the vehicle repeats, straight backwards, the
nearest observed cell of its BEV column (the road goes on under the vehicle), and ground beyond the
image sides takes the nearest image border pixel (the edge column at the same depth). Then an exact
Euclidean distance transform (``cv2.distanceTransform``, ``DIST_MASK_PRECISE``; the grid's border is not
an obstacle). An image SEDF (for figures) reads each
ground pixel's cell; pixels outside the grid (beyond the planning area, or sky) are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from psvnet.planner.camera import GroundCamera
from psvnet.planner.primitives import advance, to_world

UNKNOWN = 255  # BEV memory value of ground never observed


@dataclass(frozen=True)
class BevGrid:
    """A bird's-eye-view grid on the ground plane: cell (row, col) has its centre at
    ``x = x0 + col * res``, ``z = z0 + row * res`` (metres, ground frame)."""

    x0: float
    z0: float
    res: float
    rows: int
    cols: int

    @classmethod
    def covering(cls, xz: np.ndarray, margin_m: float, res: float, z_min: float = 0.1) -> BevGrid:
        """The grid covering ground points (..., 2) with ``margin_m`` around them (z clipped to >= ``z_min``)."""
        pts = np.asarray(xz, np.float64).reshape(-1, 2)
        lo = pts.min(0) - margin_m
        hi = pts.max(0) + margin_m
        lo[1] = max(lo[1], z_min)
        cols = int(np.ceil((hi[0] - lo[0]) / res)) + 1
        rows = int(np.ceil((hi[1] - lo[1]) / res)) + 1
        return cls(float(lo[0]), float(lo[1]), float(res), rows, cols)

    def cell(self, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of the cells nearest to ground points (..., 2); row/col clipped into the grid."""
        xz = np.asarray(xz, np.float64)
        col = np.rint((xz[..., 0] - self.x0) / self.res)
        row = np.rint((xz[..., 1] - self.z0) / self.res)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        return (np.clip(row, 0, self.rows - 1).astype(np.intp), np.clip(col, 0, self.cols - 1).astype(np.intp),
                inside)

    def to_ground(self) -> np.ndarray:
        """(3, 3) homogeneous (col, row, 1) -> ground (x, z, 1)."""
        return np.array([[self.res, 0.0, self.x0], [0.0, self.res, self.z0], [0.0, 0.0, 1.0]])


class GroundSedf:
    """Warps masks of one camera into a :class:`BevGrid` and measures ground clearance there.

    Args:
        camera: camera at the masks' resolution.
        grid: the planning area.
        bottom_rows: image rows at the bottom treated as unobserved (part of the blind zone).
    """

    def __init__(self, camera: GroundCamera, grid: BevGrid, bottom_rows: int = 0) -> None:
        self.camera = camera
        self.grid = grid
        self.warp = camera.homography @ grid.to_ground()  # BEV (col, row, 1) -> image pixel
        cols, rows = np.meshgrid(np.arange(grid.cols, dtype=np.float64), np.arange(grid.rows, dtype=np.float64))
        ground = np.stack([grid.x0 + cols * grid.res, grid.z0 + rows * grid.res], -1)
        self.ground_xz = ground  # (rows, cols, 2) cell centres
        uv, self.visible_cell = camera.project(ground)  # visible: ground in front of the camera
        col, row = np.rint(uv[..., 0]), np.rint(uv[..., 1])
        self.observed_cell = (self.visible_cell & (col >= 0) & (col < camera.width) & (row >= 0)
                              & (row < camera.height - bottom_rows))
        # blind zone: cells nearer than the first observed cell of their column
        self.first_row = np.argmax(self.observed_cell, axis=0)  # (cols,)
        below = np.arange(grid.rows)[:, None] < self.first_row[None, :]
        self.blind_cell = below & self.observed_cell.any(axis=0)[None, :]

    def bev_mask(self, mask: np.ndarray, memory: np.ndarray | None = None) -> np.ndarray:
        """(rows, cols) uint8 navigable BEV (1 / 0) of an (H, W) mask (module docstring).

        Args:
            memory: optional (rows, cols) uint8 BEV of earlier frames in the current vehicle frame
                (1 / 0 / ``UNKNOWN``), used where the image does not see the ground.
        """
        mask = np.asarray(mask)
        expected = (self.camera.height, self.camera.width)
        if mask.shape != expected:
            raise ValueError(f"GroundSedf: expected an (H, W) = {expected} mask, got shape {mask.shape}")
        scaled = np.where(mask > 0, np.uint8(255), np.uint8(0)).astype(np.uint8)
        bev = cv2.warpPerspective(scaled, self.warp, (self.grid.cols, self.grid.rows),
                                  flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        bev = ((bev == 255) & self.visible_cell).astype(np.uint8)
        bev = np.where(self.blind_cell, bev[self.first_row, np.arange(self.grid.cols)][None, :], bev)
        if memory is not None:
            memory = self._check_bev(memory, "memory")
            recall = ~self.observed_cell & (memory != UNKNOWN)
            bev[recall] = memory[recall]
        return bev

    def known(self, bev: np.ndarray, memory: np.ndarray | None = None) -> np.ndarray:
        """``bev`` (from :meth:`bev_mask`) with ``UNKNOWN`` where neither the image nor ``memory`` saw the ground
        (what may be carried to the next frame)."""
        seen = self.observed_cell if memory is None else self.observed_cell | (self._check_bev(memory, "memory")
                                                                                != UNKNOWN)
        return np.where(seen, self._check_bev(bev, "bev"), np.uint8(UNKNOWN)).astype(np.uint8)

    def distance_m(self, bev: np.ndarray) -> np.ndarray:
        """(rows, cols) float32 ground clearance D in metres of every cell of a navigable BEV (0 on
        non-navigable cells; ``inf`` everywhere when nothing in the grid is non-navigable)."""
        bev = self._check_bev(bev, "bev")
        if bev.all():
            return np.full(bev.shape, np.inf, np.float32)
        return cv2.distanceTransform(bev, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * np.float32(self.grid.res)

    def carry(self, bev: np.ndarray, curvature: float, distance_m: float) -> np.ndarray:
        """Move a BEV (1 / 0 / ``UNKNOWN``) into the vehicle frame reached by driving ``distance_m`` along an arc
        of ``curvature`` (nearest cell; ground that leaves the grid is forgotten, new ground is ``UNKNOWN``)."""
        bev = self._check_bev(bev, "bev")
        previous = to_world(advance(np.zeros(3), curvature, distance_m), self.ground_xz)
        row, col, inside = self.grid.cell(previous)
        return np.where(inside, bev[row, col], np.uint8(UNKNOWN)).astype(np.uint8)

    def _check_bev(self, bev: np.ndarray, name: str) -> np.ndarray:
        bev = np.asarray(bev)
        if bev.shape != (self.grid.rows, self.grid.cols):
            raise ValueError(f"GroundSedf: {name} must have the grid's shape {(self.grid.rows, self.grid.cols)}, "
                             f"got {bev.shape}")
        return bev.astype(np.uint8, copy=False)

    def image_sedf(self, mask: np.ndarray, radius: float, memory: np.ndarray | None = None) -> np.ndarray:
        """(H, W) float32 SEDF in [0, 1] per image pixel, NaN outside the grid or above the horizon."""
        field = scale(self.distance_m(self.bev_mask(mask, memory)), radius)
        h, w = self.camera.height, self.camera.width
        pixels = np.stack(np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)), -1)
        ground, on_ground = self.camera.backproject(pixels)
        row, col, inside = self.grid.cell(ground)
        return np.where(on_ground & inside, field[row, col], np.nan).astype(np.float32)


def scale(distance_m: np.ndarray, radius: float) -> np.ndarray:
    """SEDF ``min(D, r) / r`` of ground distances D (metres) for clearance radius ``r`` > 0 metres."""
    if not radius > 0:
        raise ValueError(f"sedf: the clearance radius must be > 0 m, got {radius}")
    return (np.minimum(np.asarray(distance_m, np.float32), np.float32(radius)) / np.float32(radius)).astype(
        np.float32, copy=False)
