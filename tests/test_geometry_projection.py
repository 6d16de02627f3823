"""LiDAR -> image projection: analytic cases, the .5 rounding rule, real KITTI scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from psvdata.geometry import lidar_to_depth, project_points, velo_to_image_matrix
from psvdata.io import read_png

# hand-built calibration: f = 128 px, centre (50, 40); velodyne x forward, y left, z up
P2 = np.array([[128.0, 0, 50, 0], [0, 128, 40, 0], [0, 0, 1, 0]])
R0 = np.eye(3)
TR = np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0]])  # cam x = -y, cam y = -z, cam z = x
H, W = 80, 100


def _calib(path: Path) -> dict[str, np.ndarray]:
    out = {}
    for line in path.read_text().splitlines():
        if ":" in line:
            key, values = line.split(":", 1)
            out[key] = np.array(values.split(), dtype=np.float64)
    return out


def test_known_point_projects_to_known_pixel():
    # velodyne (8, 1, -0.5) -> camera (-1, 0.5, 8) -> u = 128 * -1/8 + 50 = 34, v = 128 * 0.5/8 + 40 = 48
    pts = np.array([[8.0, 1.0, -0.5, 0.3]], dtype=np.float32)
    uv, z = project_points(pts, P2, R0, TR)
    np.testing.assert_allclose(uv, [[34.0, 48.0]])
    np.testing.assert_allclose(z, [8.0])
    assert uv.dtype == np.float64 and z.dtype == np.float64
    depth = lidar_to_depth(pts, P2, R0, TR, H, W)
    assert depth.dtype == np.float32 and depth.shape == (H, W)
    assert depth[48, 34] == 8.0
    assert np.count_nonzero(depth) == 1


def test_matrix_is_p2_r0_tr():
    r0 = np.array([[1.0, 0.01, 0], [-0.01, 1, 0], [0, 0, 1]])
    m = velo_to_image_matrix(P2, r0, TR)
    r4 = np.eye(4)
    r4[:3, :3] = r0
    t4 = np.eye(4)
    t4[:3] = TR
    np.testing.assert_allclose(m, P2 @ r4 @ t4)
    assert m.shape == (3, 4)


def test_nearest_point_wins_in_either_order():
    near = [8.0, 1.0, -0.5, 0]
    far = [16.0, 2.0, -1.0, 0]  # same ray, twice as far: same pixel (34, 48)
    for pts in ([near, far], [far, near]):
        depth = lidar_to_depth(np.array(pts, dtype=np.float32), P2, R0, TR, H, W)
        assert depth[48, 34] == 8.0
        assert np.count_nonzero(depth) == 1


def test_points_behind_camera_are_dropped():
    # (-8, -1, 0.5) is behind the camera; without the x[2] > 0 rule it would project to (34, 48) too
    pts = np.array([[-8.0, -1.0, 0.5, 0], [0.0, 1.0, 0.0, 0]], dtype=np.float32)
    uv, z = project_points(pts, P2, R0, TR)
    assert uv.shape == (0, 2) and z.shape == (0,)
    assert not lidar_to_depth(pts, P2, R0, TR, H, W).any()


def test_half_pixel_rounds_up():
    # u = 16 x_cam + 50 at 8 m: x_cam = -1.21875 -> u = 30.5 exactly -> column 31 (numpy round: 30)
    # y_cam = 0.03125 -> v = 40.5 -> row 41 (numpy round: 40)
    pts = np.array([[8.0, 1.21875, -0.03125, 0]], dtype=np.float32)
    uv, _ = project_points(pts, P2, R0, TR)
    assert tuple(uv[0]) == (30.5, 40.5)
    depth = lidar_to_depth(pts, P2, R0, TR, H, W)
    assert depth[41, 31] == 8.0 and np.count_nonzero(depth) == 1


def test_image_borders_follow_the_rounding_rule():
    # u = -0.5 -> column 0 (kept); u = W - 0.5 = 99.5 -> column 100 (dropped); v = -0.5 -> row 0 (kept)
    def point(u: float, v: float) -> list[float]:  # velodyne point at 8 m projecting to (u, v)
        return [8.0, -(u - 50) / 16, -(v - 40) / 16, 0.0]

    pts = np.array([point(-0.5, 10.0), point(99.5, 20.0), point(60.0, -0.5), point(60.0, -0.51)], dtype=np.float32)
    depth = lidar_to_depth(pts, P2, R0, TR, H, W)
    assert depth[10, 0] == 8.0
    assert depth[0, 60] == 8.0
    assert np.count_nonzero(depth) == 2


def test_empty_scan_and_shape_errors():
    assert not lidar_to_depth(np.zeros((0, 4), np.float32), P2, R0, TR, H, W).any()
    with pytest.raises(ValueError, match=r"points: expected shape \(N, 3\) or \(N, 4\), got \(5, 5\)"):
        lidar_to_depth(np.zeros((5, 5), np.float32), P2, R0, TR, H, W)
    with pytest.raises(ValueError, match=r"P2: expected shape \(3,4\), got \(3, 3\)"):
        project_points(np.zeros((5, 3), np.float32), np.eye(3), R0, TR)
    with pytest.raises(ValueError, match=r"Tr_velo_to_cam: expected shape"):
        velo_to_image_matrix(P2, R0, np.eye(3))
    with pytest.raises(ValueError, match="image size"):
        lidar_to_depth(np.zeros((5, 3), np.float32), P2, R0, TR, 0, W)


def _loop_reference(points, calib, h, w):
    """Slow, independent per-point implementation of data-spec section 1."""
    r0 = np.eye(4)
    r0[:3, :3] = calib["R0_rect"].reshape(3, 3)
    tr = np.eye(4)
    tr[:3] = calib["Tr_velo_to_cam"].reshape(3, 4)
    m = calib["P2"].reshape(3, 4) @ r0 @ tr
    best: dict[tuple[int, int], float] = {}
    for p in points.astype(np.float64):
        x = m @ np.array([p[0], p[1], p[2], 1.0])
        if x[2] <= 0:
            continue
        col, row = int(np.floor(x[0] / x[2] + 0.5)), int(np.floor(x[1] / x[2] + 0.5))
        if 0 <= col < w and 0 <= row < h and x[2] < best.get((row, col), np.inf):
            best[(row, col)] = x[2]
    out = np.zeros((h, w), np.float32)
    for (row, col), z in best.items():
        out[row, col] = z
    return out


@pytest.mark.parametrize("frame", ["000000", "000001", "000002"])
def test_real_kitti_scans(real_data, frame):
    root = real_data / "kitti_object" / "training"
    calib = _calib(root / "calib" / f"{frame}.txt")
    points = np.fromfile(root / "velodyne" / f"{frame}.bin", dtype="<f4").reshape(-1, 4)
    h, w = read_png(root / "image_2" / f"{frame}.png").shape[:2]
    depth = lidar_to_depth(points, calib["P2"].reshape(3, 4), calib["R0_rect"].reshape(3, 3),
                           calib["Tr_velo_to_cam"].reshape(3, 4), h, w)
    assert depth.shape == (h, w)
    filled = depth > 0
    assert 0.03 < filled.mean() < 0.06  # about 4% of the pixels
    values = depth[filled]
    assert values.min() > 0 and values.max() <= 80.0
    rows = np.nonzero(filled.any(axis=1))[0]
    assert rows.min() >= 90  # nothing high above the horizon (one frame has a tree top at row 96)
    assert filled[:115].sum() < 0.01 * filled.sum()
    if frame == "000001":  # exact agreement with a per-point loop (slow: one frame only)
        np.testing.assert_array_equal(depth, _loop_reference(points, calib, h, w))


def test_any_float_layout_gives_the_same_map():
    """float32 (N,4), a strided float64 (N,3) view and a Fortran-ordered copy project alike; float16 works."""
    rng = np.random.default_rng(5)
    pts = np.concatenate([rng.uniform([2, -8, -3], [40, 8, 2], (2000, 3)), rng.uniform(0, 1, (2000, 1))], 1)
    pts = pts.astype(np.float32)
    ref = lidar_to_depth(pts, P2, R0, TR, H, W)
    assert 200 < np.count_nonzero(ref) < 2000  # many pixels, some with several points
    np.testing.assert_array_equal(lidar_to_depth(pts.astype(np.float64)[:, :3], P2, R0, TR, H, W), ref)
    np.testing.assert_array_equal(lidar_to_depth(np.asfortranarray(pts), P2, R0, TR, H, W), ref)
    half = pts.astype(np.float16)  # other float types go through float64
    np.testing.assert_array_equal(lidar_to_depth(half, P2, R0, TR, H, W),
                                  lidar_to_depth(half.astype(np.float64), P2, R0, TR, H, W))
    uv, z = project_points(pts, P2, R0, TR)
    cols, rows = np.floor(uv[:, 0] + 0.5).astype(int), np.floor(uv[:, 1] + 0.5).astype(int)
    inside = (cols >= 0) & (cols < W) & (rows >= 0) & (rows < H)
    expected = np.full((H, W), np.inf)
    np.minimum.at(expected, (rows[inside], cols[inside]), z[inside])
    np.testing.assert_array_equal(ref, np.where(np.isinf(expected), 0, expected).astype(np.float32))
