"""Densification: linear is exact on a plane inside the hull, nearest fills, none is identity."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import Delaunay

from psvdata.geometry import densify_depth, lidar_to_depth
from psvdata.geometry.densify import hull_mask

H, W = 40, 60


def _sparse_plane(seed=0, fraction=0.05):
    """A depth plane affine in pixel coordinates, sampled at random pixels of the lower 3/4."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[:H, :W]
    plane = (5.0 + 0.05 * cols + 0.2 * rows).astype(np.float32)
    keep = (rng.random((H, W)) < fraction) & (rows >= 10)
    return np.where(keep, plane, 0).astype(np.float32), plane


def _delaunay_cover(sparse):
    rows, cols = np.nonzero(sparse)
    tri = Delaunay(np.stack([cols, rows], 1).astype(float))
    v, u = np.mgrid[: sparse.shape[0], : sparse.shape[1]]
    return tri.find_simplex(np.stack([u.ravel(), v.ravel()], 1).astype(float)).reshape(sparse.shape) >= 0


def test_linear_exact_on_plane_inside_hull_zero_outside():
    sparse, plane = _sparse_plane()
    dense = densify_depth(sparse)  # linear is the default
    assert dense.dtype == np.float32 and dense.shape == sparse.shape
    inside = _delaunay_cover(sparse)
    assert 0.3 < inside.mean() < 0.95
    np.testing.assert_array_equal(dense > 0, inside)
    np.testing.assert_allclose(dense[inside], plane[inside], rtol=1e-5)
    assert not dense[:10].any()  # nothing above the top sample row
    np.testing.assert_array_equal(dense[sparse > 0], sparse[sparse > 0])  # samples kept exactly


def test_nearest_fills_hull_with_nearest_sample():
    sparse, _ = _sparse_plane(seed=1)
    dense = densify_depth(sparse, "nearest")
    inside = _delaunay_cover(sparse)
    np.testing.assert_array_equal(dense > 0, inside)
    sr, sc = np.nonzero(sparse)
    for r, c in zip(*np.nonzero(inside & (sparse == 0)), strict=True):
        dist2 = (sr - r) ** 2 + (sc - c) ** 2
        nearest_values = sparse[sr[dist2 == dist2.min()], sc[dist2 == dist2.min()]]
        assert dense[r, c] in nearest_values


def test_none_is_identity():
    sparse, _ = _sparse_plane()
    out = densify_depth(sparse, "none")
    np.testing.assert_array_equal(out, sparse)
    assert out is not sparse


def test_degenerate_inputs():
    empty = np.zeros((H, W), np.float32)
    for method in ("linear", "nearest"):
        np.testing.assert_array_equal(densify_depth(empty, method), empty)
    line = empty.copy()
    line[20, 5:50:5] = 3.0  # collinear samples: a hull without area
    np.testing.assert_array_equal(densify_depth(line), line)
    with pytest.raises(ValueError, match="finite values >= 0"):
        densify_depth(np.full((4, 4), np.nan, np.float32))
    with pytest.raises(ValueError, match="finite values >= 0"):
        densify_depth(-np.ones((4, 4), np.float32))
    with pytest.raises(ValueError, match=r"expected shape \(H, W\), got \(2, 4, 4\)"):
        densify_depth(np.ones((2, 4, 4), np.float32))
    with pytest.raises(ValueError, match="expected one of"):
        densify_depth(empty, "cubic")


def test_hull_mask_includes_boundary_pixels():
    # triangle (0,0), (8,0), (0,8) in (col, row): pixel centres with col + row <= 8 are inside
    mask = hull_mask(np.array([0, 0, 8]), np.array([0, 8, 0]), (10, 10))
    r, c = np.mgrid[:10, :10]
    np.testing.assert_array_equal(mask, (r + c) <= 8)
    assert hull_mask(np.array([1, 2, 3]), np.array([1, 2, 3]), (5, 5)) is None  # collinear


def _calib(path: Path) -> dict[str, np.ndarray]:
    return {line.split(":", 1)[0]: np.array(line.split(":", 1)[1].split(), float)
            for line in path.read_text().splitlines() if ":" in line}


def test_real_scan_densified(real_data):
    root = real_data / "kitti_object" / "training"
    calib = _calib(root / "calib" / "000001.txt")
    points = np.fromfile(root / "velodyne" / "000001.bin", dtype="<f4").reshape(-1, 4)
    sparse = lidar_to_depth(points, calib["P2"].reshape(3, 4), calib["R0_rect"].reshape(3, 3),
                            calib["Tr_velo_to_cam"].reshape(3, 4), 375, 1242)
    dense = densify_depth(sparse, "linear")
    np.testing.assert_array_equal(dense > 0, _delaunay_cover(sparse))  # exact hull == triangulated area
    assert 0.5 < (dense > 0).mean() < 0.8
    top = np.nonzero((sparse > 0).any(axis=1))[0].min()
    assert not dense[:top].any()
    assert dense.max() <= sparse.max() and dense[dense > 0].min() >= sparse[sparse > 0].min()
    nearest = densify_depth(sparse, "nearest")
    np.testing.assert_array_equal(nearest > 0, dense > 0)
    assert set(np.unique(nearest)) <= set(np.unique(sparse))


def test_linear_matches_scipy_griddata_on_random_values():
    from scipy.interpolate import LinearNDInterpolator

    rng = np.random.default_rng(3)
    sparse, _ = _sparse_plane(seed=2, fraction=0.08)
    rows, cols = np.nonzero(sparse)
    sparse[rows, cols] = rng.uniform(2.0, 60.0, rows.size).astype(np.float32)
    dense = densify_depth(sparse, "linear")
    ref = LinearNDInterpolator(np.stack([cols, rows], 1).astype(float), sparse[rows, cols].astype(float), fill_value=0)
    v, u = np.mgrid[:H, :W]
    expected = ref(np.stack([u.ravel(), v.ravel()], 1).astype(float)).reshape(H, W)
    np.testing.assert_allclose(dense, expected, rtol=1e-5, atol=1e-5)


def test_real_scan_linear_equals_scipy_linear_nd_interpolator(real_data):
    """On a real HDL-64E scan (thousands of cocircular pixel quads) the values are scipy's own interpolant's."""
    from scipy.interpolate import LinearNDInterpolator

    root = real_data / "kitti_object" / "training"
    calib = _calib(root / "calib" / "000001.txt")
    points = np.fromfile(root / "velodyne" / "000001.bin", dtype="<f4").reshape(-1, 4)
    sparse = lidar_to_depth(points, calib["P2"].reshape(3, 4), calib["R0_rect"].reshape(3, 3),
                            calib["Tr_velo_to_cam"].reshape(3, 4), 375, 1242)
    rows, cols = np.nonzero(sparse)
    ref = LinearNDInterpolator(np.stack([cols, rows], 1).astype(float), sparse[rows, cols].astype(float), fill_value=0)
    v, u = np.mgrid[:375, :1242]
    expected = ref(np.stack([u.ravel(), v.ravel()], 1).astype(float)).reshape(375, 1242).astype(np.float32)
    dense = densify_depth(sparse, "linear")
    np.testing.assert_allclose(dense, expected, rtol=1e-6, atol=0)
