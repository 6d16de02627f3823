"""Cityscapes disparity -> depth: known planes, invalid codes, the max-depth rule, resizing."""

from __future__ import annotations

import numpy as np
import pytest

from psvdata.geometry import disparity_to_depth, resize_disparity


def test_fronto_parallel_plane():
    # baseline 0.2 m, fx 2000 px, plane at 10 m: d = 40 px -> p = 40 * 256 + 1
    raw = np.full((6, 8), 40 * 256 + 1, np.uint16)
    depth = disparity_to_depth(raw, 0.2, 2000.0)
    assert depth.dtype == np.float32 and depth.shape == (6, 8)
    np.testing.assert_array_equal(depth, np.float32(10.0))


def test_ground_plane():
    # camera 2 m above a flat road, fx = fy = 1200, baseline 0.25: d(v) = B fx (v - cy) / (h fy) = (v - cy) / 8,
    # multiples of 1/8 px: exactly representable in the raw encoding
    fx, baseline, cam_h, cy = 1200.0, 0.25, 2.0, 40
    v = np.arange(100)
    below = v > cy
    raw = np.zeros((100, 3), np.uint16)
    raw[below] = ((v[below] - cy) * 32 + 1)[:, None]  # p = 256 d + 1
    depth = disparity_to_depth(raw, baseline, fx, max_depth=1e5)
    y = depth[below, 0] * (v[below] - cy) / fx  # back-projected height of each row's points
    np.testing.assert_allclose(y, cam_h, rtol=1e-6)
    assert not depth[~below].any()


def test_invalid_codes_and_max_depth_drop():
    raw = np.array([[0, 1, 2, 257]], np.uint16)  # p = 2 -> d = 1/256 px -> 102400 m -> dropped
    depth = disparity_to_depth(raw, 0.2, 2000.0, max_depth=80.0)
    np.testing.assert_array_equal(depth[0, :3], 0)
    assert depth[0, 3] == 0  # p = 257: d = 1 px -> 400 m > 80 m: dropped, not clipped
    assert disparity_to_depth(raw, 0.2, 2000.0, max_depth=500.0)[0, 3] == pytest.approx(400.0)
    exact = disparity_to_depth(np.array([[5 * 256 + 1]], np.uint16), 0.2, 2000.0, max_depth=80.0)
    assert exact[0, 0] == 80.0  # exactly max_depth is kept


def test_bad_inputs():
    with pytest.raises(ValueError, match="raw integer PNG values"):
        disparity_to_depth(np.ones((2, 2), np.float32), 0.2, 2000.0)
    with pytest.raises(ValueError, match=r"expected shape \(H, W\)"):
        disparity_to_depth(np.ones((2, 2, 3), np.uint16), 0.2, 2000.0)
    with pytest.raises(ValueError, match="baseline"):
        disparity_to_depth(np.ones((2, 2), np.uint16), 0.0, 2000.0)


def test_resize_keeps_depth_and_scales_intrinsics():
    rng = np.random.default_rng(0)
    raw = rng.integers(2000, 20000, (8, 12)).astype(np.uint16)
    raw[0, 0], raw[1, 1] = 0, 1
    k = np.array([[2000.0, 0, 5.5], [0, 2000.0, 3.5], [0, 0, 1]])
    small, k2 = resize_disparity(raw, k, 4, 6)
    assert small.shape == (4, 6) and small.dtype == np.uint16
    np.testing.assert_allclose(k2, [[1000.0, 0, 2.5], [0, 1000.0, 1.5], [0, 0, 1]])
    # output (i, j) samples input (2i + 1, 2j + 1) (centre-aligned nearest); depth unchanged up to rounding
    src = raw[1::2, 1::2]
    np.testing.assert_array_equal(small == 1, src == 1)
    valid = src > 1
    d_small = disparity_to_depth(small, 0.2, k2[0, 0], max_depth=1e4)
    d_src = disparity_to_depth(src, 0.2, k[0, 0], max_depth=1e4)
    np.testing.assert_allclose(d_small[valid], d_src[valid], rtol=2e-3)
    assert small[0, 0] == raw[1, 1] == 1  # invalid codes stay invalid
