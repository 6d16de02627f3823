"""Surface normals from depth: the SNE estimator (Fan et al., ECCV 2020) and PCA normals (open3d).

Both return unit normals in camera axes (x right, y down, z forward), oriented "up" (a flat road
ahead of the camera is about ``(0, -1, 0)``), with invalid pixels set to exactly ``(0, 0, -1)``.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from psvdata.geometry import _kernels
from psvdata.geometry._checks import check_depth2d

# The 8 neighbours q of a pixel p as (row, column) offsets into a 1-pixel zero-padded array, in the
# order of the published estimator's difference kernels (row-major over the 3x3 window, centre skipped).
_NEIGHBOURS = ((0, 0), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1), (2, 2))
_PI32 = float(np.float32(3.141592657))  # the published constant, as float32 (== float32(pi))
# Pixels per CPU band: bands run in parallel on a small thread pool (the kernel releases the GIL), and each
# band's padded rows (5 float32 arrays) stay in the CPU cache.
_BAND_ROWS_PIXELS = 32768


def _intrinsics_torch(K: Any, batch: int) -> tuple[torch.Tensor, ...]:
    """fx, fy, cx, cy as float32 tensors of shape (B,1,1,1) from K (3,3)/(3,4) or (B,3,3)/(B,3,4)."""
    k = K.detach().to(dtype=torch.float32, device="cpu") if torch.is_tensor(K) else torch.as_tensor(
        np.asarray(K, dtype=np.float32))
    if k.ndim == 2:
        k = k.unsqueeze(0)
    if k.ndim != 3 or k.shape[1:] not in ((3, 3), (3, 4)) or k.shape[0] not in (1, batch):
        raise ValueError(f"K: expected shape (3,3), (3,4), ({batch},3,3) or ({batch},3,4), got {tuple(np.shape(K))}")
    if not bool(torch.isfinite(k).all()):
        raise ValueError("K: expected finite intrinsics, got non-finite entries")
    k = k.expand(batch, -1, -1)

    def entry(i: int, j: int) -> torch.Tensor:
        return k[:, i, j].reshape(batch, 1, 1, 1).clone()

    return entry(0, 0), entry(1, 1), entry(0, 2), entry(1, 2)


def sne_normals(depth: Any, K: Any, *, horizon_mask: bool = False) -> Any:
    """SNE surface normals, numerically faithful to the published PyTorch estimator (data-spec section 5).

    Steps (float32 throughout, as published):

    1. ``X = Z (u - cx) / fx`` and ``Y = Z (v - cy) / fx`` (the published estimator uses fx for Y).
    2. With ``horizon_mask`` (KITTI): where ``Y <= 0`` set ``Z = 0`` and ``Y = 0`` (X is kept, as published).
       NaN depths are set to 0, as published.
    3. ``I = 1 / Z``; ``Gu = I(v, u+1) - I(v, u-1)``, ``Gv = I(v+1, u) - I(v-1, u)`` with zero padding;
       ``nx = fx Gu``, ``ny = fy Gv``. The published estimator computes these with ``F.conv2d``, which
       multiplies every tap of the 3x3 kernel, zeros included; so an infinite ``I`` (a zero depth)
       anywhere in the 3x3 window gives ``inf * 0 = NaN`` and makes the pixel invalid. This is reproduced
       exactly (the difference itself is computed directly, which gives the same float as the conv).
    4. ``phi = atan(ny / nx) + pi`` (atan, not atan2).
    5. For the 8 neighbours q: ``nz_q = (nx dX + ny dY) / dZ`` with ``dX = X(p) - X(q)`` etc. (zero
       padding); unit candidates ``(nx, ny, nz_q) / |.|`` with NaN components set to 0, summed to S.
    6. ``theta = -atan((Sx cos(phi) + Sy sin(phi)) / Sz)``; ``n = (sin t cos p, sin t sin p, cos t)``.
    7. Pixels with a NaN normal become exactly ``(0, 0, -1)``; every normal with ``ny > 0`` is negated.

    On CPU one fused numba kernel (:func:`psvdata.geometry._kernels.sne_band`) computes every step, in
    bands of rows on ``torch.get_num_threads()`` threads (set it to 1 inside ``--jobs`` worker processes),
    with the angles of steps 6-7 taken by algebraic identities; its normals equal those of a direct
    ``F.conv2d`` port of the published estimator (:func:`psvdata.bench.sne_conv2d_reference`) to float32
    round-off (<= 1e-5 rad), invalid pixels identical (issue 26, decision 2; tested). On other devices (GPU
    batches) the torch ops of :func:`_sne_torch` run, bit-identical to that port. Not differentiable (the
    input is detached).

    Args:
        depth: Z-depth in metres, 0 = invalid: numpy (H,W) or torch (B,1,H,W).
        K: intrinsics (3,3) or projection (3,4) (numpy or torch), or torch/numpy (B,3,3) / (B,3,4)
            for per-frame intrinsics. Only fx, fy, cx, cy are used.
        horizon_mask: apply the KITTI horizon mask of step 2 (on for KITTI, off elsewhere).

    Returns:
        float32 unit normals: numpy (3,H,W) for numpy input, torch (B,3,H,W) for torch input.
    """
    if torch.is_tensor(depth):
        if depth.ndim != 4 or depth.shape[1] != 1:
            raise ValueError(f"depth: expected a torch tensor of shape (B,1,H,W), got {tuple(depth.shape)}")
        if depth.is_complex() or depth.dtype == torch.bool:
            raise ValueError(f"depth: expected a real-valued tensor, got dtype {depth.dtype}")
        z = depth.detach().to(dtype=torch.float32)
        intrinsics = [t.to(z.device) for t in _intrinsics_torch(K, z.shape[0])]
        return _sne_banded(z, *intrinsics, horizon_mask=horizon_mask)
    z = torch.from_numpy(np.ascontiguousarray(check_depth2d(depth))).reshape(1, 1, *np.shape(depth))
    return _sne_banded(z, *_intrinsics_torch(K, 1), horizon_mask=horizon_mask)[0].numpy()


def _sne_banded(
    depth: torch.Tensor, fx: torch.Tensor, fy: torch.Tensor, cx: torch.Tensor, cy: torch.Tensor, *, horizon_mask: bool
) -> torch.Tensor:
    """SNE of (B,1,H,W) float32 depth: the numba kernel on CPU, :func:`_sne_torch` on other devices.

    On CPU the image is cut into bands of rows run on ``torch.get_num_threads()`` threads, each band one
    call of the fused kernel :func:`psvdata.geometry._kernels.sne_band` (which releases the GIL). The
    estimator is a 3x3 stencil, so the result is bit-identical to the whole image in one piece (tested).
    """
    b, _, h, w = depth.shape
    if depth.device.type != "cpu":
        return _sne_torch(depth, fx, fy, cx, cy, horizon_mask=horizon_mask)
    z = depth.contiguous().numpy()
    k = [t.reshape(b).numpy() for t in (fx, fy, cx, cy)]
    band = max(1, _BAND_ROWS_PIXELS // w)
    out = np.empty((b, 3, h, w), dtype=np.float32)
    tasks = [(i, r0) for i in range(b) for r0 in range(0, h, band)]

    def run(task: tuple[int, int]) -> None:
        i, r0 = task
        n = min(h, r0 + band) - r0
        _kernels.sne_band(z[i, 0], k[0][i], k[1][i], k[2][i], k[3][i], horizon_mask, r0, n, out[i, :, r0:r0 + n])

    workers = min(torch.get_num_threads(), len(tasks))
    if workers <= 1:
        for task in tasks:
            run(task)
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, tasks))
    return torch.from_numpy(out)


def _sne_torch(
    depth: torch.Tensor,
    fx: torch.Tensor,
    fy: torch.Tensor,
    cx: torch.Tensor,
    cy: torch.Tensor,
    *,
    horizon_mask: bool,
) -> torch.Tensor:
    """SNE on (B,1,H,W) float32 depth with (B,1,1,1) intrinsics -> (B,3,H,W) float32, in torch ops.

    The path for GPU batches; on CPU the fused kernel of :func:`_sne_banded` gives the same bits.
    """
    _, _, h, w = depth.shape
    v_map = torch.arange(h, dtype=torch.float32, device=depth.device).view(1, 1, h, 1)
    u_map = torch.arange(w, dtype=torch.float32, device=depth.device).view(1, 1, 1, w)
    Z = depth.clone()
    Y = Z * (v_map - cy) / fx
    X = Z * (u_map - cx) / fx
    if horizon_mask:
        above = Y <= 0
        Z.masked_fill_(above, 0.0)
        Y.masked_fill_(above, 0.0)
    Z.masked_fill_(torch.isnan(Z), 0.0)
    D = torch.reciprocal(Z)  # inverse depth, inf where Z == 0

    # conv2d-faithful gradients: NaN wherever the 3x3 window holds an infinite I
    poisoned = F.max_pool2d(torch.isinf(D).to(torch.float32), 3, stride=1, padding=1) > 0
    Dp = F.pad(D, (1, 1, 1, 1))
    Gu = Dp[:, :, 1:-1, 2:] - Dp[:, :, 1:-1, :-2]
    Gv = Dp[:, :, 2:, 1:-1] - Dp[:, :, :-2, 1:-1]
    nx = Gu.mul_(fx).masked_fill_(poisoned, math.nan)
    ny = Gv.mul_(fy).masked_fill_(poisoned, math.nan)
    del Dp, D, poisoned

    phi = torch.atan(ny / nx).add_(_PI32)
    nxy2 = nx * nx + ny * ny

    Xp, Yp, Zp = (F.pad(t, (1, 1, 1, 1)) for t in (X, Y, Z))
    sum_nx = torch.zeros_like(Z)
    sum_ny = torch.zeros_like(Z)
    sum_nz = torch.zeros_like(Z)
    nz_i = torch.empty_like(Z)
    tmp = torch.empty_like(Z)
    norm = torch.empty_like(Z)
    for dy, dx in _NEIGHBOURS:
        # nz_i = (nx * (X - Xq) + ny * (Y - Yq)) / (Z - Zq), in the published operation order
        torch.sub(X, Xp[:, :, dy:dy + h, dx:dx + w], out=tmp)
        torch.mul(nx, tmp, out=nz_i)
        torch.sub(Y, Yp[:, :, dy:dy + h, dx:dx + w], out=tmp)
        tmp.mul_(ny)
        nz_i.add_(tmp)
        torch.sub(Z, Zp[:, :, dy:dy + h, dx:dx + w], out=tmp)
        nz_i.div_(tmp)
        # unit candidate, NaN components -> 0
        torch.mul(nz_i, nz_i, out=norm)
        norm.add_(nxy2).sqrt_()
        for total, comp in ((sum_nx, nx), (sum_ny, ny), (sum_nz, nz_i)):
            torch.div(comp, norm, out=tmp)
            total.add_(tmp.nan_to_num_(nan=0.0, posinf=math.inf, neginf=-math.inf))
    del Xp, Yp, Zp, nz_i, tmp, norm, nxy2

    a = torch.cos(phi)
    s = torch.sin(phi)
    theta = torch.atan((sum_nx.mul_(a).add_(sum_ny.mul_(s))).div_(sum_nz)).neg_()
    sin_t = torch.sin(theta)
    out_nx = sin_t * a
    out_ny = sin_t.mul_(s)
    out_nz = torch.cos(theta)
    invalid = torch.isnan(out_nz)
    out_nx.masked_fill_(invalid, 0.0)
    out_ny.masked_fill_(invalid, 0.0)
    out_nz.masked_fill_(invalid, -1.0)
    sign = torch.where(out_ny > 0, -1.0, 1.0)
    return torch.cat([out_nx * sign, out_ny * sign, out_nz * sign], dim=1)


def backproject(depth: np.ndarray, K: Any) -> np.ndarray:
    """Camera-frame points of a depth map: ``X = Z (u - cx) / fx``, ``Y = Z (v - cy) / fy``, Z.

    Args:
        depth: (H,W) Z-depth in metres.
        K: (3,3) intrinsics or (3,4) projection matrix.

    Returns:
        (H,W,3) float32 points in metres (u = column, v = row, 0-based).
    """
    z = check_depth2d(depth)
    fx, fy, cx, cy = _intrinsics_np(K)
    h, w = z.shape
    u = np.arange(w, dtype=np.float32)[None, :]
    v = np.arange(h, dtype=np.float32)[:, None]
    return np.stack([z * (u - cx) / fx, z * (v - cy) / fy, z], axis=-1).astype(np.float32, copy=False)


def _intrinsics_np(K: Any) -> tuple[np.float32, np.float32, np.float32, np.float32]:
    k = np.asarray(K.detach().cpu() if torch.is_tensor(K) else K, dtype=np.float32)
    if k.shape not in ((3, 3), (3, 4)):
        raise ValueError(f"K: expected shape (3,3) or (3,4), got {k.shape}")
    if not np.all(np.isfinite(k)):
        raise ValueError("K: expected finite intrinsics, got non-finite entries")
    return k[0, 0], k[1, 1], k[0, 2], k[1, 2]


def pca_normals(depth: np.ndarray, K: Any, *, knn: int = 16) -> np.ndarray:
    """PCA normals of the back-projected cloud (open3d ``estimate_normals`` with a KNN search).

    Each valid pixel (finite depth > 0) is back-projected with :func:`backproject`; open3d fits a plane
    to its ``knn`` nearest 3-D neighbours. Normals are oriented towards the camera (``n . p <= 0``),
    then, like SNE, every normal with ``ny > 0`` is negated so that normals point up. Invalid pixels,
    and pixels whose normal open3d could not estimate, are ``(0, 0, -1)``.

    Args:
        depth: (H,W) Z-depth in metres, 0 = invalid.
        K: (3,3) intrinsics or (3,4) projection matrix.
        knn: number of neighbours of the plane fit (>= 3).

    Returns:
        (3,H,W) float32 unit normals.
    """
    import open3d as o3d

    if int(knn) != knn or knn < 3:
        raise ValueError(f"knn: expected an integer >= 3, got {knn!r}")
    points = backproject(depth, K)
    z = points[..., 2]
    valid = np.isfinite(z) & (z > 0)
    h, w = z.shape
    out = np.zeros((h, w, 3), dtype=np.float32)
    out[..., 2] = -1.0
    if valid.sum() >= 3:
        xyz = points[valid].astype(np.float64)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=int(knn)))
        n = np.asarray(cloud.normals, dtype=np.float64)
        n[np.einsum("ij,ij->i", n, xyz) > 0] *= -1.0  # towards the camera at the origin
        n[n[:, 1] > 0] *= -1.0  # then up, like SNE
        length = np.linalg.norm(n, axis=1)
        ok = np.isfinite(length) & (length > 0.5)
        n[~ok] = (0.0, 0.0, -1.0)
        out[valid] = n.astype(np.float32)
    return np.ascontiguousarray(out.transpose(2, 0, 1))
