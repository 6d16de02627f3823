"""Densification of sparse LiDAR depth maps (data-spec section 1).

Rules (decided here, tested in ``tests/test_geometry_densify.py``):

- The *hull* is the set of pixels whose centre ``(col, row)`` lies in the closed convex hull of the
  centres of the valid (non-zero) pixels. It is computed exactly in integer arithmetic, so pixels on
  the hull boundary are inside. Everything outside the hull is 0; in particular nothing is filled above
  the top LiDAR row, as in SNE-RoadSeg's published KITTI depth.
- ``linear``: piecewise-linear interpolation over a Delaunay triangulation of the valid pixel centres
  (:func:`psvdata.geometry.delaunay.delaunay_triangles`: exact integer predicates, a documented
  deterministic tie-break where cocircular pixels make it non-unique; where it is unique, the
  triangulation of Qhull and so of ``scipy.interpolate.griddata(method="linear")``), evaluated at every hull
  pixel. The triangles are scan-converted here with exact integer edge functions (a pixel centre on an
  edge shared by two triangles takes either value: they agree up to float rounding) instead of scipy's
  point location, whose per-triangle LAPACK calls crawl when the BLAS thread pool is oversubscribed.
  A hull pixel that the triangulation does not cover (not observed) takes its nearest valid value.
- ``nearest``: every hull pixel takes the depth of its nearest valid pixel (Euclidean distance in
  pixels; ``scipy.ndimage.distance_transform_edt``, ties broken by its deterministic scan order).
- ``none``: the sparse map unchanged (a float32 copy).
- Valid pixels always keep their exact input value. With fewer than 3 valid pixels, or all of them on
  one line (a hull without area), there is nothing to interpolate and the sparse map is returned.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from psvdata.geometry._checks import check_depth2d
from psvdata.geometry._kernels import finish_linear, raster_delaunay
from psvdata.geometry.delaunay import delaunay_triangles

METHODS = ("linear", "nearest", "none")


def densify_depth(sparse: np.ndarray, method: str = "linear") -> np.ndarray:
    """Densify a sparse depth map inside the convex hull of its valid pixels.

    Args:
        sparse: (H,W) depth in metres, 0 = empty; finite and non-negative.
        method: ``"linear"`` (default), ``"nearest"`` or ``"none"`` (see the module docstring).

    Returns:
        (H,W) float32 depth in metres, 0 outside the hull of the valid pixels.
    """
    if method not in METHODS:
        raise ValueError(f"densify method: expected one of {list(METHODS)}, got {method!r}")
    depth = check_depth2d(sparse, "sparse depth").copy()
    if not np.all(np.isfinite(depth)) or (depth < 0).any():
        raise ValueError("sparse depth: expected finite values >= 0 (0 = empty), got NaN, inf or negative values")
    if method == "none":
        return depth
    valid = depth > 0
    rows, cols = np.nonzero(valid)
    if rows.size < 3:
        return depth
    intervals = _hull_intervals(rows, cols, depth.shape)
    if intervals is None:
        return depth
    if method == "nearest":
        hull = _interval_mask(*intervals, depth.shape[1])
        fill = hull & ~valid
        depth[fill] = depth.ravel()[_nearest(valid)[fill]]
        return depth
    dense = _rasterise_linear(rows, cols, depth[rows, cols], depth.shape)
    if finish_linear(dense, *intervals, depth):  # hull pixels no triangle covered: nearest valid value
        missed = np.isnan(dense)
        dense[missed] = depth.ravel()[_nearest(valid)[missed]]
    return dense


def _rasterise_linear(rows: np.ndarray, cols: np.ndarray, values: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Piecewise-linear interpolant of ``values`` at integer points, on the pixel grid (NaN outside).

    Each Delaunay triangle is scan-converted exactly: per row, its pixel centres form the column interval
    allowed by its three edge functions (integer arithmetic); inside, the value is the triangle's plane
    (one numba loop over the triangles, set-up included: :func:`psvdata.geometry._kernels.raster_delaunay`).
    """
    simplices = delaunay_triangles(cols, rows)
    dense = np.full(shape, np.nan, dtype=np.float32)
    raster_delaunay(np.ascontiguousarray(simplices, dtype=np.int32), cols.astype(np.int64), rows.astype(np.int64),
                    np.ascontiguousarray(values, dtype=np.float32), dense)
    return dense


def _nearest(valid: np.ndarray) -> np.ndarray:
    """(H,W) flat index of the nearest valid pixel of every pixel."""
    idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    return idx[0] * valid.shape[1] + idx[1]


def hull_mask(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> np.ndarray | None:
    """Pixels whose centre lies in the closed convex hull of the integer points ``(cols, rows)``.

    Exact (integer arithmetic): for every hull edge ``a -> b`` (counter-clockwise in (col, row)
    coordinates) a pixel ``p`` is inside when ``cross(b - a, p - a) >= 0``; per row this bounds the
    column from one side, so the hull is one column interval per row.

    Args:
        rows, cols: (N,) integer pixel coordinates.
        shape: (H, W) of the output.

    Returns:
        (H,W) bool mask, or None when the hull has no area (fewer than 3 non-collinear points).
    """
    intervals = _hull_intervals(rows, cols, shape)
    return None if intervals is None else _interval_mask(*intervals, shape[1])


def _interval_mask(lo: np.ndarray, hi: np.ndarray, width: int) -> np.ndarray:
    """(H,W) bool mask of the column intervals ``lo[r] .. hi[r]`` of each row."""
    c = np.arange(width, dtype=np.int64)[None, :]
    return (c >= lo[:, None]) & (c <= hi[:, None])


def _hull_intervals(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]
                    ) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`hull_mask` as one closed column interval per row: (H,) int64 ``lo``, ``hi`` (empty where
    ``lo > hi``), or None when the hull has no area."""
    h, w = shape
    pts = np.stack([cols, rows], axis=1).astype(np.int32)
    hull = cv2.convexHull(pts, clockwise=False).reshape(-1, 2).astype(np.int64)
    if len(hull) < 3 or cv2.contourArea(hull.astype(np.int32)) == 0:
        return None
    a = hull
    b = np.roll(hull, -1, axis=0)
    e = b - a  # (E, 2) edge vectors (dx, dy)
    # orientation: make the signed area positive for cross(e, p - a) >= 0 to mean inside
    area2 = np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])
    if area2 < 0:
        e, a = -e, b
    r = np.arange(h, dtype=np.int64)[:, None]  # (H, 1)
    # cross = dx * (r - ay) - dy * (c - ax) >= 0  <=>  dy * c <= dx * (r - ay) + dy * ax
    dx, dy, ax, ay = e[:, 0], e[:, 1], a[:, 0], a[:, 1]
    num = dx * (r - ay) + dy * ax  # (H, E)
    big = np.int64(w + 1)
    upper = np.where(dy > 0, np.floor_divide(num, np.where(dy > 0, dy, 1)), big)
    lower = np.where(dy < 0, -np.floor_divide(-num, np.where(dy < 0, dy, 1)), -big)  # ceil(num / dy)
    row_ok = np.all((dy != 0) | (num >= 0), axis=1)
    hi = np.where(row_ok, upper.min(axis=1), -1)
    lo = np.where(row_ok, lower.max(axis=1), w)
    return np.ascontiguousarray(lo, dtype=np.int64), np.ascontiguousarray(hi, dtype=np.int64)
