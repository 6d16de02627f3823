"""Densification: linear is exact on a plane inside the hull, nearest fills, none is identity."""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
import pytest
from scipy.spatial import Delaunay

from psvdata.geometry import densify_depth, lidar_to_depth
from psvdata.geometry.delaunay import delaunay_triangles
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


def test_linear_equals_scipy_griddata_where_the_triangulation_is_unique():
    """Random pixels with no four cocircular (checked exactly): the values are Qhull's interpolant's."""
    from scipy.interpolate import LinearNDInterpolator
    from test_geometry_delaunay import assert_valid_delaunay

    rng = np.random.default_rng(3)
    h, w = 200, 300
    for _ in range(20):
        flat = rng.choice(h * w, 40, replace=False)
        rows, cols = flat // w, flat % w
        if assert_valid_delaunay(cols, rows, delaunay_triangles(cols, rows)) == 0:
            break
    else:
        pytest.fail("no tie-free sample drawn")
    sparse = np.zeros((h, w), np.float32)
    sparse[rows, cols] = rng.uniform(2.0, 60.0, rows.size).astype(np.float32)
    dense = densify_depth(sparse, "linear")
    ref = LinearNDInterpolator(np.stack([cols, rows], 1).astype(float), sparse[rows, cols].astype(float), fill_value=0)
    v, u = np.mgrid[:h, :w]
    expected = ref(np.stack([u.ravel(), v.ravel()], 1).astype(float)).reshape(h, w)
    np.testing.assert_allclose(dense, expected, rtol=1e-5, atol=1e-5)


def test_real_scan_linear_is_the_interpolant_of_its_delaunay_triangulation(real_data):
    """On a real HDL-64E scan (thousands of cocircular pixel quads, so the triangulation is not unique) the
    values are the piecewise-linear interpolant over the triangulation used (matplotlib's interpolator, an
    independent point-location and evaluation), and that triangulation is a valid Delaunay one."""
    from matplotlib.tri import LinearTriInterpolator, Triangulation
    from test_geometry_delaunay import assert_valid_delaunay

    root = real_data / "kitti_object" / "training"
    calib = _calib(root / "calib" / "000001.txt")
    points = np.fromfile(root / "velodyne" / "000001.bin", dtype="<f4").reshape(-1, 4)
    sparse = lidar_to_depth(points, calib["P2"].reshape(3, 4), calib["R0_rect"].reshape(3, 3),
                            calib["Tr_velo_to_cam"].reshape(3, 4), 375, 1242)
    rows, cols = np.nonzero(sparse)
    triangles = delaunay_triangles(cols, rows)
    assert_valid_delaunay(cols, rows, triangles)
    ref = LinearTriInterpolator(Triangulation(cols.astype(float), rows.astype(float), triangles),
                                sparse[rows, cols].astype(float))
    v, u = np.mgrid[:375, :1242]
    expected = np.ma.filled(ref(u.astype(float), v.astype(float)), 0.0).astype(np.float32)
    dense = densify_depth(sparse, "linear")
    np.testing.assert_allclose(dense, expected, rtol=1e-5, atol=1e-4)


@numba.njit(cache=False)
def _previous_raster(r_lo, r_hi, dx, dy, cj, rj, alpha, beta, gamma, dense):
    w = dense.shape[1]
    for t in range(r_lo.shape[0]):
        for r in range(r_lo[t], r_hi[t] + 1):
            lower, upper, empty = 0, w - 1, False
            for e in range(3):
                num = dx[t, e] * (r - rj[t, e]) + dy[t, e] * cj[t, e]
                d = dy[t, e]
                if d > 0:
                    upper = min(upper, num // d)
                elif d < 0:
                    lower = max(lower, -((-num) // d))
                elif num < 0:
                    empty = True
            if not empty:
                for c in range(lower, upper + 1):
                    dense[r, c] = alpha[t] * c + beta[t] * r + gamma[t]


def _previous_linear(sparse: np.ndarray) -> np.ndarray:
    """The linear densification as it was before the fused kernel (numpy set-up of every triangle, then a
    numba scan-conversion loop, then the hull mask), on the same triangulation: the reference the fused
    path must equal bit for bit."""
    from psvdata.geometry.densify import _nearest

    depth = sparse.astype(np.float32)
    valid = depth > 0
    rows, cols = np.nonzero(valid)
    simplices = delaunay_triangles(cols, rows)
    vc, vr = cols[simplices].astype(np.int64), rows[simplices].astype(np.int64)
    z = depth[rows, cols].astype(np.float64)[simplices]
    area2 = (vc[:, 1] - vc[:, 0]) * (vr[:, 2] - vr[:, 0]) - (vr[:, 1] - vr[:, 0]) * (vc[:, 2] - vc[:, 0])
    keep = area2 != 0
    vc, vr, z, area2 = vc[keep], vr[keep], z[keep], area2[keep]
    flip = area2 < 0
    for arr in (vc, vr, z):
        arr[flip, 1], arr[flip, 2] = arr[flip, 2].copy(), arr[flip, 1].copy()
    area2 = np.abs(area2)
    j, k = np.array([1, 2, 0]), np.array([2, 0, 1])
    dx, dy = vc[:, k] - vc[:, j], vr[:, k] - vr[:, j]
    cj, rj = vc[:, j], vr[:, j]
    alpha = -(z * dy).sum(axis=1) / area2
    beta = (z * dx).sum(axis=1) / area2
    gamma = (z * (dy * cj - dx * rj)).sum(axis=1) / area2
    dense = np.full(depth.shape, np.nan, dtype=np.float32)
    _previous_raster(vr.min(axis=1), vr.max(axis=1), dx, dy, cj, rj, alpha, beta, gamma, dense)
    hull = hull_mask(rows, cols, depth.shape)
    missed = hull & np.isnan(dense)
    if missed.any():
        dense[missed] = depth.ravel()[_nearest(valid)[missed]]
    dense[~hull | np.isnan(dense)] = 0.0
    dense[valid] = depth[valid]
    return dense


def test_fused_linear_equals_previous_implementation_bit_for_bit(real_data):
    """The fused numba path gives the very float32 bits of the previous numpy + numba path: on a real
    HDL-64E scan (at the KITTI size and an odd one) and on small random maps with equal values and holes."""
    root = real_data / "kitti_object" / "training"
    calib = _calib(root / "calib" / "000001.txt")
    points = np.fromfile(root / "velodyne" / "000001.bin", dtype="<f4").reshape(-1, 4)
    maps = [lidar_to_depth(points, calib["P2"].reshape(3, 4), calib["R0_rect"].reshape(3, 3),
                           calib["Tr_velo_to_cam"].reshape(3, 4), h, w) for h, w in ((375, 1242), (376, 1241))]
    rng = np.random.default_rng(7)
    for _ in range(40):
        h, w = rng.integers(5, 50, 2)
        values = rng.uniform(1.0, 80.0, (h, w)).astype(np.float32)
        maps.append(np.where(rng.random((h, w)) < rng.uniform(0.02, 0.3), np.round(values, 1), 0).astype(np.float32))
    for sparse in maps:
        if (sparse > 0).sum() < 3 or hull_mask(*np.nonzero(sparse), sparse.shape) is None:
            continue
        np.testing.assert_array_equal(densify_depth(sparse, "linear").view(np.uint32),
                                      _previous_linear(sparse).view(np.uint32))
