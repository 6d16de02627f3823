"""Normals brought to the network size by averaging only the measured normals (issue 17 item 1)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from psvnet.resample import area_weights, resize_normals


def test_area_weights_equal_opencv_inter_area() -> None:
    image = np.random.default_rng(0).random((375, 1242)).astype(np.float32)
    ours = area_weights(375, 64) @ image @ area_weights(1242, 208).T
    assert np.abs(ours - cv2.resize(image, (208, 64), interpolation=cv2.INTER_AREA)).max() < 1e-5
    assert np.allclose(area_weights(7, 3).sum(axis=1), 1.0)


def test_holes_never_mix_into_valid_normals_and_noise_is_averaged() -> None:
    rng = np.random.default_rng(1)
    h, w = 60, 120
    road = np.array([0.0, -1.0, 0.0])
    normals = road[:, None, None] + rng.normal(0.0, 0.3, (3, h, w))  # stereo-like noise
    normals /= np.linalg.norm(normals, axis=0, keepdims=True)
    missing = np.zeros((h, w), bool)
    missing[:, :30] = True  # a hole: the first two output columns are fully missing
    missing[:, 30:40] = rng.random((h, 10)) < 0.4  # a cell with 40 % holes
    normals[:, missing] = np.array([0.0, 0.0, -1.0])[:, None]
    out = resize_normals(normals.astype(np.float32), (4, 8))  # 15 x 15 pixel cells
    sentinel = np.all(out == np.array([0, 0, -1], np.float32)[:, None, None], axis=0)
    assert sentinel[:, :2].all() and not sentinel[:, 2:].any()
    valid = out[:, ~sentinel]
    assert np.allclose(np.linalg.norm(valid, axis=0), 1.0, atol=1e-5)
    # only measured normals averaged: every valid cell points up, even beside the hole (a bilinear or
    # area resize of the raw map would pull column 2 towards (0, 0, -1))
    assert (valid[1] < -0.95).all() and np.abs(valid[2]).max() < 0.2
    bilinear = cv2.resize(np.ascontiguousarray(normals.transpose(1, 2, 0)), (8, 4), interpolation=cv2.INTER_LINEAR)
    assert np.median(np.abs(bilinear[..., 1] + 1.0)) > 2 * np.median(np.abs(out[1, ~sentinel] + 1.0))


def test_too_few_measured_pixels_make_a_missing_cell() -> None:
    normals = np.zeros((3, 10, 10), np.float32)
    normals[2] = -1.0
    normals[:, :4, :] = np.array([0.0, -1.0, 0.0], np.float32)[:, None, None]  # 40 % measured
    assert np.array_equal(resize_normals(normals, (1, 1))[:, 0, 0], [0, 0, -1])
    assert np.allclose(resize_normals(normals, (1, 1), min_share=0.3)[:, 0, 0], [0, -1, 0])
    with pytest.raises(ValueError, match=r"\(3, H, W\)"):
        resize_normals(normals[0], (1, 1))


def test_batch_version_equals_the_numpy_one() -> None:
    import torch

    from psvnet.resample import resize_normals_batch

    rng = np.random.default_rng(2)
    normals = rng.normal(size=(2, 3, 50, 90)).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[0, :, :20] = np.array([0, 0, -1], np.float32)[:, None, None]
    batch = resize_normals_batch(torch.from_numpy(normals), (7, 13)).numpy()
    for i in range(2):
        assert np.abs(batch[i] - resize_normals(normals[i], (7, 13))).max() < 1e-5


@pytest.mark.parametrize(("n_in", "n_out"), [(375, 192), (1242, 624), (375, 384), (1242, 1248), (7, 3), (90, 13),
                                             (100, 100), (64, 16)])
def test_area_taps_are_the_non_zero_area_weights(n_in: int, n_out: int) -> None:
    from psvnet.resample import area_taps

    index, weight = area_taps(n_in, n_out)
    dense = np.zeros((n_out, n_in), np.float32)
    np.add.at(dense, (np.arange(n_out)[:, None].repeat(index.shape[1], 1), index), weight)
    assert np.array_equal(dense, area_weights(n_in, n_out).astype(np.float32))


def _holey_kitti_map(seed: int) -> np.ndarray:
    """(3, 375, 1242) float32 noisy road normals, 30 % random holes, none above row 120 (the horizon)."""
    rng = np.random.default_rng(seed)
    normals = (np.array([0.0, -1.0, 0.0])[:, None, None] + rng.normal(0, 0.4, (3, 375, 1242))).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=0, keepdims=True)
    normals[:, rng.random((375, 1242)) < 0.3] = np.array([0, 0, -1], np.float32)[:, None]
    normals[:, :120] = np.array([0, 0, -1], np.float32)[:, None, None]
    return normals


@pytest.mark.parametrize("size", [(192, 624), (384, 1248), (64, 208), (20, 40)])
def test_batch_version_equals_the_dense_area_matrices_at_the_network_sizes(size: tuple[int, int]) -> None:
    """The banded batch path (weighted gathers) equals the numpy one (dense matrix products) on a KITTI-sized
    map with holes, downscaled and upscaled, and (20, 40) falls back to the matrices (wide bands)."""
    import torch

    from psvnet.resample import resize_normals_batch

    normals = _holey_kitti_map(4)
    batch = resize_normals_batch(torch.from_numpy(normals)[None], size)[0].numpy()
    ref = resize_normals(normals, size)
    assert np.abs(batch - ref).max() < 1e-5
    sentinel = np.array([0, 0, -1], np.float32)[:, None, None]
    assert np.array_equal(np.all(batch == sentinel, 0), np.all(ref == sentinel, 0))


@pytest.mark.parametrize("size", [(192, 624), (384, 1248), (64, 208), (20, 40), (375, 1242)])
def test_cpu_kernel_equals_the_torch_and_numpy_versions(size: tuple[int, int]) -> None:
    """The one-pass numba kernel of the Predictor (issue 13) pools with the torch version's taps in its order:
    equal to float32 round-off (torch's square root is not always correctly rounded), the same missing cells,
    the numpy (training) version to 1e-5; one thread or two, batch of two frames or one, the same bits."""
    import torch

    from psvnet.resample import resize_normals_batch
    from psvnet.resample_numba import resize_normals_cpu

    frames = np.stack([_holey_kitti_map(5), _holey_kitti_map(6)])
    ours = resize_normals_cpu(torch.from_numpy(frames), size).numpy()
    assert ours.shape == (2, 3, *size) and ours.dtype == np.float32
    ref = resize_normals_batch(torch.from_numpy(frames), size).numpy()
    assert np.abs(ours - ref).max() <= 2.5e-7
    sentinel = np.array([0, 0, -1], np.float32)[:, None, None]
    for i in range(2):
        assert np.array_equal(np.all(ours[i] == sentinel, 0), np.all(ref[i] == sentinel, 0))
        assert np.abs(ours[i] - resize_normals(frames[i], size)).max() < 1e-5
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = resize_normals_cpu(torch.from_numpy(frames[1:]), size).numpy()
    finally:
        torch.set_num_threads(threads)
    assert np.array_equal(one[0], ours[1])


def test_cpu_kernel_applies_the_measured_share_rule() -> None:
    import torch

    from psvnet.resample_numba import resize_normals_cpu

    normals = np.zeros((3, 10, 10), np.float32)
    normals[2] = -1.0
    normals[:, :4, :] = np.array([0.0, -1.0, 0.0], np.float32)[:, None, None]  # 40 % measured
    batch = torch.from_numpy(normals)[None]
    assert np.array_equal(resize_normals_cpu(batch, (1, 1))[0, :, 0, 0].numpy(), [0, 0, -1])
    assert np.allclose(resize_normals_cpu(batch, (1, 1), min_share=0.3)[0, :, 0, 0].numpy(), [0, -1, 0])
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        resize_normals_cpu(batch[0], (1, 1))
