"""Fused numba kernels of the geometry hot paths (compiled on first use, cached on disk).

Every kernel repeats the float operations of the numpy/torch code it replaces in the same order and
precision (float32 where that code is float32, no fast-math, no fused multiply-add), so results are
bit-identical; the tests compare them. Square roots and angles are left to torch: on CPU torch takes
them from MKL's vector math library, whose float32 results are not always the correctly rounded ones
that numba would give. ``cache=True`` writes the machine code next to this file (or to numba's user
cache where that is read-only), so only the first process on a machine pays the compile (seconds).
"""

from __future__ import annotations

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}  # numpy error model: x / 0 gives inf or NaN

# The 8 neighbours of the SNE estimator as (row, column) offsets, in the order of its difference kernels
SNE_NEIGHBOURS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)], np.int64)


@numba.njit(**_JIT)
def sne_candidates(depth, fx, fy, cx, cy, horizon_mask, r0, nx, ny, nz, sq):
    """SNE steps 1-5 up to the square roots, for the rows ``r0 .. r0+n-1`` of ``depth``.

    Args:
        depth: (H,W) float32 Z-depth in metres, 0 = invalid (NaN allowed); rows ``r0-1 .. r0+n`` are read.
        fx, fy, cx, cy: float32 intrinsics. horizon_mask: step 2's KITTI mask.
        r0: first image row of the band.
        nx, ny: (n,W) float32 outputs ``fx Gu``, ``fy Gv``; NaN where the 3x3 window of the inverse
            depth holds an infinity (as the published ``F.conv2d`` gives).
        nz, sq: (8,n,W) float32 outputs per neighbour: ``nz_q`` and ``nx^2 + ny^2 + nz_q^2``.
    """
    h, w = depth.shape
    n = nx.shape[0]
    a = max(0, r0 - 1)
    m = min(h, r0 + n + 1) - a
    # X, Y, Z, inverse depth of image rows a .. a+m-1, zero-padded by one pixel (padded row = row - r0 + 1)
    off = r0 - a
    shape = (n + 2, w + 2)
    X = np.zeros(shape, np.float32)
    Y = np.zeros(shape, np.float32)
    Z = np.zeros(shape, np.float32)
    D = np.zeros(shape, np.float32)
    bad = np.zeros(shape, np.uint8)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for k in range(m):
        i = k + 1 - off
        v = np.float32(a + k)
        for j in range(w):
            z = depth[a + k, j]
            y = z * (v - cy) / fx
            x = z * (np.float32(j) - cx) / fx
            above = horizon_mask and y <= zero
            z = zero if above else z
            y = zero if above else y
            z = zero if z != z else z
            d = one / z
            X[i, j + 1] = x
            Y[i, j + 1] = y
            Z[i, j + 1] = z
            D[i, j + 1] = d
            bad[i, j + 1] = np.uint8(abs(d) == np.inf)
    nan = np.float32(np.nan)
    for r in range(n):
        i = r + 1
        for j in range(w):
            c = j + 1
            poisoned = (bad[i - 1, c - 1] | bad[i - 1, c] | bad[i - 1, c + 1] | bad[i, c - 1] | bad[i, c]
                        | bad[i, c + 1] | bad[i + 1, c - 1] | bad[i + 1, c] | bad[i + 1, c + 1])
            gx = (D[i, c + 1] - D[i, c - 1]) * fx
            gy = (D[i + 1, c] - D[i - 1, c]) * fy
            nx[r, j] = nan if poisoned else gx
            ny[r, j] = nan if poisoned else gy
    for q in range(8):
        di = SNE_NEIGHBOURS[q, 0]
        dj = SNE_NEIGHBOURS[q, 1]
        for r in range(n):
            i = r + 1
            for j in range(w):
                c = j + 1
                px = nx[r, j]
                py = ny[r, j]
                num = px * (X[i, c] - X[i + di, c + dj]) + py * (Y[i, c] - Y[i + di, c + dj])
                z = num / (Z[i, c] - Z[i + di, c + dj])
                nz[q, r, j] = z
                sq[q, r, j] = (px * px + py * py) + z * z


@numba.njit(**_JIT)
def sne_sums(nx, ny, nz, norm, sum_x, sum_y, sum_z):
    """SNE step 5: sum over the 8 neighbours of the unit candidates ``(nx, ny, nz_q) / norm_q``, NaN -> 0.

    Args:
        nx, ny: (n,W) float32. nz, norm: (8,n,W) float32. sum_x, sum_y, sum_z: (n,W) float32 outputs.
    """
    zero = np.float32(0.0)
    sum_x[:] = zero
    sum_y[:] = zero
    sum_z[:] = zero
    n, w = nx.shape
    for q in range(8):
        for r in range(n):
            for j in range(w):
                d = norm[q, r, j]
                ux = nx[r, j] / d
                uy = ny[r, j] / d
                uz = nz[q, r, j] / d
                sum_x[r, j] += zero if ux != ux else ux
                sum_y[r, j] += zero if uy != uy else uy
                sum_z[r, j] += zero if uz != uz else uz


@numba.njit(**_JIT)
def sne_tangent(sum_x, sum_y, sum_z, cos_phi, sin_phi, out):
    """SNE step 6: ``out = (Sx cos(phi) + Sy sin(phi)) / Sz`` (the argument of theta's atan); all (n,W)."""
    n, w = out.shape
    for r in range(n):
        for j in range(w):
            out[r, j] = (sum_x[r, j] * cos_phi[r, j] + sum_y[r, j] * sin_phi[r, j]) / sum_z[r, j]


@numba.njit(**_JIT)
def sne_finish(sin_t, cos_t, cos_phi, sin_phi, out):
    """SNE steps 6-7: ``n = (sin t cos p, sin t sin p, cos t)``, NaN -> (0, 0, -1), flipped where ``ny > 0``.

    Args:
        sin_t, cos_t, cos_phi, sin_phi: (n,W) float32. out: (3,n,W) float32 output.
    """
    n, w = sin_t.shape
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for r in range(n):
        for j in range(w):
            cz = cos_t[r, j]
            invalid = cz != cz
            cx = zero if invalid else sin_t[r, j] * cos_phi[r, j]
            cy = zero if invalid else sin_t[r, j] * sin_phi[r, j]
            cz = -one if invalid else cz
            sign = -one if cy > zero else one
            out[0, r, j] = cx * sign
            out[1, r, j] = cy * sign
            out[2, r, j] = cz * sign
