"""SNE and PCA normals: planes of known orientation, the invalid-pixel rule, a literal reference,
real KITTI depth_u16 and ORFD dense_depth frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from psvdata.geometry import backproject, pca_normals, sne_normals
from psvdata.io import read_png_u16

K = np.array([[300.0, 0, 40.3], [0, 300.0, 25.7], [0, 0, 1]])
H, W = 60, 80


def _plane_depth(normal, offset, k=K, shape=(H, W)):
    """Exact Z-depth of the plane ``n . P = offset`` (camera frame), 0 where it is not in front."""
    h, w = shape
    v, u = np.mgrid[:h, :w].astype(np.float64)
    rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)])
    denom = np.tensordot(np.asarray(normal, float), rays, axes=1)
    with np.errstate(divide="ignore"):
        z = offset / denom
    z[~np.isfinite(z) | (z <= 0) | (z > 1e4)] = 0
    return z.astype(np.float32)


def _up(normal):
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    return -n if n[1] > 0 else n


def _interior(depth):
    """Pixels whose whole 3x3 window has depth, away from the image border."""
    ok = depth > 0
    out = np.zeros_like(ok)
    out[1:-1, 1:-1] = np.all([ok[1 + dy:ok.shape[0] - 1 + dy, 1 + dx:ok.shape[1] - 1 + dx]
                              for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
    return out


PLANES = [
    ((0.0, 1.0, 0.0), 1.65),  # ground plane y = 1.65 m below the camera
    ((0.3, -1.0, 0.05), 1.0),  # tilted plane, visible in part of the image
    ((0.2, 0.5, -1.0), -6.0),  # a wall facing the camera, slightly turned
]


@pytest.mark.parametrize(("normal", "offset"), PLANES)
def test_plane_gives_its_normal(normal, offset):
    depth = _plane_depth(normal, offset)
    n = sne_normals(depth, K)
    assert isinstance(n, np.ndarray) and n.dtype == np.float32 and n.shape == (3, H, W)
    inner = _interior(depth)
    assert inner.sum() > 500
    err = np.abs(n[:, inner] - _up(normal)[:, None]).max()
    assert err < 1e-3


def test_torch_batched_matches_numpy_per_frame():
    k2 = np.array([[250.0, 0, 35.0], [0, 260.0, 30.0], [0, 0, 1]])
    d1 = _plane_depth(*PLANES[1])
    d2 = _plane_depth(*PLANES[2], k=k2)
    batch = torch.from_numpy(np.stack([d1, d2])[:, None])
    ks = torch.from_numpy(np.stack([K, k2]))
    out = sne_normals(batch, ks)
    assert torch.is_tensor(out) and out.dtype == torch.float32 and out.shape == (2, 3, H, W)
    np.testing.assert_array_equal(out[0].numpy(), sne_normals(d1, K))
    np.testing.assert_array_equal(out[1].numpy(), sne_normals(d2, k2))
    # one shared K for the batch, given as a 3x4 projection matrix (torch)
    p = torch.from_numpy(np.hstack([K, np.zeros((3, 1))]))
    shared = sne_normals(torch.from_numpy(np.stack([d1, d1])[:, None]), p)
    np.testing.assert_array_equal(shared[1].numpy(), sne_normals(d1, K))


def test_invalid_pixels_poison_their_3x3_window():
    depth = _plane_depth(*PLANES[2])
    assert depth.all()
    depth[20, 30] = 0
    n = sne_normals(depth, K)
    window = np.zeros((H, W), bool)
    window[19:22, 29:32] = True
    np.testing.assert_array_equal(n[:, window], np.tile([[0.0], [0.0], [-1.0]], (1, 9)))
    # pixels 2 away from the hole have a clean window: their normal is the plane's
    np.testing.assert_allclose(n[:, 20, 32], _up(PLANES[2][0]), atol=1e-3)
    np.testing.assert_allclose(n[:, 18, 30], _up(PLANES[2][0]), atol=1e-3)
    # NaN depths count as holes, as in the published estimator
    depth[40, 50] = np.nan
    n = sne_normals(depth, K)
    assert np.isfinite(n).all()
    np.testing.assert_array_equal(n[:, 39:42, 49:52].reshape(3, -1), np.tile([[0.0], [0.0], [-1.0]], (1, 9)))


def test_horizon_mask():
    depth = _plane_depth(*PLANES[2])  # a wall covering the whole image
    plain = sne_normals(depth, K, horizon_mask=False)
    masked = sne_normals(depth, K, horizon_mask=True)
    cy_row = int(np.floor(K[1, 2]))  # rows v <= cy have Y <= 0
    # masked: rows up to cy and the row below them (its window touches them) are (0, 0, -1)
    assert (masked[:, : cy_row + 2] == np.array([0, 0, -1.0])[:, None, None]).all()
    assert not np.allclose(masked[:, cy_row + 2 : -1, 1:-1], np.array([0, 0, -1.0])[:, None, None])
    np.testing.assert_array_equal(masked[:, cy_row + 2 :], plain[:, cy_row + 2 :])
    inner_above = np.zeros((H, W), bool)
    inner_above[1:cy_row + 1, 1:-1] = True
    np.testing.assert_allclose(plain[:, inner_above].T, np.tile(_up(PLANES[2][0]), (inner_above.sum(), 1)), atol=1e-3)


def _conv3x3(image, kernel):
    """Literal zero-padded 3x3 cross-correlation multiplying every tap (as F.conv2d), float32."""
    h, w = image.shape
    padded = np.zeros((h + 2, w + 2), np.float32)
    padded[1:-1, 1:-1] = image
    out = np.zeros((h, w), np.float32)
    with np.errstate(invalid="ignore", over="ignore"):
        for i in range(h):
            for j in range(w):
                acc = np.float32(0)
                for a in range(3):
                    for b in range(3):
                        acc = np.float32(acc + np.float32(kernel[a][b]) * padded[i + a, j + b])
                out[i, j] = acc
    return out


def _sne_reference(depth, k, horizon_mask):
    """Slow, literal SNE following data-spec section 5 step by step (float32)."""
    f32 = np.float32
    h, w = depth.shape
    fx, fy, cx, cy = f32(k[0, 0]), f32(k[1, 1]), f32(k[0, 2]), f32(k[1, 2])
    Z = depth.astype(f32).copy()
    X = np.zeros((h, w), f32)
    Y = np.zeros((h, w), f32)
    for v in range(h):
        for u in range(w):
            X[v, u] = Z[v, u] * (f32(u) - cx) / fx
            Y[v, u] = Z[v, u] * (f32(v) - cy) / fx  # fx, as published
    if horizon_mask:
        above = Y <= 0
        Z[above] = 0
        Y[above] = 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = f32(1) / Z
        gu = _conv3x3(inv, [[0, 0, 0], [-1, 0, 1], [0, 0, 0]])
        gv = _conv3x3(inv, [[0, -1, 0], [0, 0, 0], [0, 1, 0]])
        out = np.zeros((3, h, w), f32)
        for v in range(h):
            for u in range(w):
                nx, ny = gu[v, u] * fx, gv[v, u] * fy
                phi = f32(np.arctan(f32(ny / nx))) + f32(np.pi)
                s = np.zeros(3, f32)
                for dv in (-1, 0, 1):
                    for du in (-1, 0, 1):
                        if dv == 0 and du == 0:
                            continue
                        q = (v + dv, u + du)
                        inside = 0 <= q[0] < h and 0 <= q[1] < w
                        dX = X[v, u] - (X[q] if inside else f32(0))
                        dY = Y[v, u] - (Y[q] if inside else f32(0))
                        dZ = Z[v, u] - (Z[q] if inside else f32(0))
                        nz = f32(nx * dX + ny * dY) / dZ
                        norm = np.sqrt(f32(nx * nx + ny * ny) + f32(nz * nz))
                        cand = np.array([nx / norm, ny / norm, nz / norm], f32)
                        cand[np.isnan(cand)] = 0
                        s += cand
                theta = -np.arctan(f32(s[0] * np.cos(phi) + s[1] * np.sin(phi)) / s[2])
                n = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], f32)
                if not np.all(np.isfinite(n)):
                    n = np.array([0, 0, -1], f32)
                if n[1] > 0:
                    n = -n
                out[:, v, u] = n
    return out


@pytest.mark.parametrize("horizon_mask", [False, True])
def test_matches_literal_reference(horizon_mask):
    rng = np.random.default_rng(7)
    h, w = 14, 17
    depth = (_plane_depth((0.1, 0.9, -0.4), -3.0, shape=(h, w)) + rng.uniform(-0.2, 0.2, (h, w))).astype(np.float32)
    depth[rng.random((h, w)) < 0.12] = 0
    k = np.array([[20.0, 0, 8.2], [0, 22.0, 5.6], [0, 0, 1]])
    ref = _sne_reference(depth, k, horizon_mask)
    ours = sne_normals(depth, k, horizon_mask=horizon_mask)
    assert (ref[2] == -1).sum() > 20 and (ref[2] != -1).sum() > 20  # both kinds of pixel present
    np.testing.assert_allclose(ours, ref, atol=1e-5, rtol=0)


def test_shape_errors():
    with pytest.raises(ValueError, match=r"depth: expected shape \(H, W\), got \(1, 4, 5\)"):
        sne_normals(np.ones((1, 4, 5), np.float32), K)
    with pytest.raises(ValueError, match=r"expected a torch tensor of shape \(B,1,H,W\), got \(4, 5\)"):
        sne_normals(torch.ones(4, 5), K)
    with pytest.raises(ValueError, match=r"K: expected shape"):
        sne_normals(np.ones((4, 5), np.float32), np.eye(2))
    with pytest.raises(ValueError, match=r"K: expected shape"):
        sne_normals(torch.ones(2, 1, 4, 5), torch.eye(3).repeat(3, 1, 1))


def _calib(path: Path) -> dict[str, np.ndarray]:
    return {line.split(":", 1)[0]: np.array(line.split(":", 1)[1].split(), float)
            for line in path.read_text().splitlines() if ":" in line}


def _unit(n):
    return np.allclose(np.linalg.norm(n, axis=0), 1.0, atol=1e-4)


def test_real_kitti_depth_u16(real_data):
    root = real_data / "kitti_road" / "testing"
    depth = read_png_u16(root / "depth_u16" / "um_000000.png").astype(np.float32) / 1000.0
    k = _calib(root / "calib" / "um_000000.txt")["P2"].reshape(3, 4)[:, :3]
    n = sne_normals(depth, k, horizon_mask=True)
    assert n.shape == (3, *depth.shape)
    assert np.isfinite(n).all() and _unit(n)
    h, w = depth.shape
    lower_middle = n[:, int(0.8 * h):, int(0.4 * w):int(0.6 * w)]
    ny = lower_middle[1]
    assert np.median(ny) < -0.95
    assert (ny < -0.9).mean() > 0.8
    assert (n[:, :150] == np.array([0, 0, -1.0])[:, None, None]).all()  # no depth above the horizon


def test_real_orfd_dense_depth(real_data):
    root = real_data / "orfd" / "testing" / "y0613_1242"
    for calib_file in sorted((root / "calib").glob("*.txt"))[:2]:
        depth = read_png_u16(root / "dense_depth" / f"{calib_file.stem}.png").astype(np.float32) / 256.0
        k = _calib(calib_file)["cam_K"].reshape(3, 3)
        n = sne_normals(depth, k, horizon_mask=False)
        assert np.isfinite(n).all() and _unit(n)
        assert (n[2] != -1).mean() > 0.3  # mostly valid where the dense depth is
        assert (n[1] <= 0).all()  # oriented up


def test_backproject_known_pixel():
    depth = np.full((4, 5), 2.0, np.float32)
    k = np.array([[100.0, 0, 2.0], [0, 50.0, 1.0], [0, 0, 1]])
    pts = backproject(depth, k)
    assert pts.shape == (4, 5, 3) and pts.dtype == np.float32
    np.testing.assert_allclose(pts[3, 4], [2.0 * 2 / 100, 2.0 * 2 / 50, 2.0])


def test_pca_normals_on_plane():
    normal = PLANES[1][0]
    depth = _plane_depth(normal, PLANES[1][1], shape=(30, 40))
    depth[5:10, 5:12] = 0  # a hole
    n = pca_normals(depth, K, knn=16)
    assert n.shape == (3, 30, 40) and n.dtype == np.float32
    valid = depth > 0
    assert valid.sum() > 300 and (~valid).sum() > 10
    np.testing.assert_allclose(n[:, valid].T, np.tile(_up(normal), (valid.sum(), 1)), atol=1e-3)
    assert (n[:, ~valid] == np.array([0, 0, -1.0])[:, None]).all()


MAX_ANGLE_RAD = 1e-5  # issue 26, decision 2: the CPU kernel's angles within float32 round-off of the published ones


def assert_equal_to_float32_round_off(ours: np.ndarray, ref: np.ndarray) -> float:
    """Invalid pixels (exactly (0, 0, -1)) identical, every other normal within MAX_ANGLE_RAD; (3,...) arrays.
    Returns the largest angle (rad)."""
    invalid = (ref[0] == 0) & (ref[1] == 0) & (ref[2] == -1)
    np.testing.assert_array_equal((ours[0] == 0) & (ours[1] == 0) & (ours[2] == -1), invalid)
    a, b = (x[:, ~invalid].reshape(3, -1).T.astype(np.float64) for x in (ours, ref))
    angle = np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), (a * b).sum(axis=1))
    assert angle.max(initial=0.0) <= MAX_ANGLE_RAD, angle.max()
    return float(angle.max(initial=0.0))


def test_equals_the_published_conv2d_port_to_float32_round_off(real_data):
    """Every real depth frame (KITTI's three SNE-RoadSeg depths with the horizon mask, two ORFD dense depths):
    the same invalid pixels as a direct ``F.conv2d`` port of the published estimator, angles within 1e-5 rad
    (measured: <= 1.6e-6)."""
    from psvdata.bench import sne_conv2d_reference

    frames = []
    for root in (real_data / "kitti_road" / "testing", real_data / "kitti_road_extra"):
        for png in sorted((root / "depth_u16").glob("*.png")):
            k = _calib(root / "calib" / f"{png.stem}.txt")["P2"].reshape(3, 4)[:, :3]
            frames.append((read_png_u16(png).astype(np.float32) / 1000.0, k, True))
    orfd = real_data / "orfd" / "testing" / "y0613_1242"
    for calib_file in sorted((orfd / "calib").glob("*.txt"))[:2]:
        depth = read_png_u16(orfd / "dense_depth" / f"{calib_file.stem}.png").astype(np.float32) / 256.0
        frames.append((depth, _calib(calib_file)["cam_K"].reshape(3, 3), False))
    assert len(frames) == 5
    for depth, k, mask in frames:
        ref = sne_conv2d_reference(depth, k, horizon_mask=mask)
        assert_equal_to_float32_round_off(sne_normals(depth, k, horizon_mask=mask), np.asarray(ref))


def _holey_depth(seed: int, shape=(37, 53)) -> np.ndarray:
    """A noisy wall with holes, NaNs and a few tiny depths (1/Z overflows to inf) to cover every rule."""
    rng = np.random.default_rng(seed)
    depth = _plane_depth(PLANES[2][0], PLANES[2][1], shape=shape) + rng.uniform(-0.3, 0.3, shape).astype(np.float32)
    depth[rng.random(shape) < 0.1] = 0
    depth[rng.random(shape) < 0.02] = np.nan
    depth[rng.random(shape) < 0.01] = 1e-39
    return depth.astype(np.float32)


@pytest.mark.parametrize("horizon_mask", [False, True])
def test_torch_path_matches_cpu_kernel(horizon_mask):
    """The torch ops (the path of GPU batches, run here on CPU; bit-identical to the published port) and the
    fused CPU kernel: the same invalid pixels, angles within float32 round-off, on holes, NaNs and overflows."""
    from psvdata.geometry.normals import _intrinsics_torch, _sne_torch

    k2 = np.array([[250.0, 0, 20.0], [0, 260.0, 14.0], [0, 0, 1]])
    batch = torch.from_numpy(np.stack([_holey_depth(1), _holey_depth(2)])[:, None])
    ks = np.stack([K, k2])
    ours = sne_normals(batch, torch.from_numpy(ks), horizon_mask=horizon_mask)
    ref = _sne_torch(batch, *_intrinsics_torch(torch.from_numpy(ks), 2), horizon_mask=horizon_mask)
    assert (ref[:, 2] == -1).float().mean() > 0.1 and (ref[:, 2] != -1).float().mean() > 0.1
    for i in range(2):
        assert_equal_to_float32_round_off(ours[i].numpy(), ref[i].numpy())


def test_bands_do_not_change_the_result(monkeypatch):
    """One-row bands on two threads give exactly the normals of the whole image in one band."""
    import psvdata.geometry.normals as normals

    depth = _holey_depth(3)
    monkeypatch.setattr(normals, "_BAND_ROWS_PIXELS", 10**9)
    whole = sne_normals(depth, K, horizon_mask=True)
    monkeypatch.setattr(normals, "_BAND_ROWS_PIXELS", 1)
    np.testing.assert_array_equal(sne_normals(depth, K, horizon_mask=True), whole)
