"""Fused numba kernels of the geometry hot paths (compiled on first use, cached on disk).

The densification kernels repeat the float operations of the numpy code they replace in the same order
and precision (no fast-math, no fused multiply-add), so results are bit-identical; the tests compare
them. The SNE kernel repeats the published estimator's float32 operations up to its angles, which it
takes by algebraic identities (square roots only): its normals equal the published ones to float32
round-off, <= 1e-5 rad (issue 26, decision 2; tested). The projection kernel applies data-spec section 1's
rule point by point in float64 (tested against a per-point reference on real scans).

Each kernel is compiled for the array types its caller passes (explicit signatures) when this module
is imported, with ``cache=True``: the machine code is written next to this file (or to numba's user
cache where that is read-only), so only the first import on a machine compiles (seconds) and later ones
load it; the converter's forkserver imports it once for all its workers.
"""

from __future__ import annotations

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}  # numpy error model: x / 0 gives inf or NaN

# The 8 neighbours of the SNE estimator as (row, column) offsets, in the order of its difference kernels
SNE_PI32 = np.float32(3.141592657)  # the published constant, as float32 (== float32(pi))
SNE_SMALL_RATIO = np.float32(2.0 ** -8)  # below it |ny / nx|, phi is formed as published (its sine's sign)
SNE_NEIGHBOURS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)], np.int64)


@numba.njit("void(f4[::1], f4[::1], f4[::1])", **_JIT)
def _cos_sin_atan(t, cos_out, sin_out):
    """``cos(atan t)``, ``sin(atan t)`` from square roots only (no angle), elementwise: ``1 / sqrt(1 + t^2)``
    and ``t / sqrt(1 + t^2)``, through ``u = 1 / t`` where ``|t| > 1`` (so ``t = +-inf`` gives ``(0, +-1)``
    and nothing overflows); NaN stays NaN. Branch-free, so the loop vectorises. All (W,) float32."""
    one = np.float32(1.0)
    for j in range(t.shape[0]):
        x = t[j]
        big = abs(x) > one
        u = one / x if big else x
        root = np.sqrt(one + u * u)
        cos_out[j] = abs(u) / root if big else one / root
        sin_out[j] = (one if x > 0 else -one) / root if big else u / root


@numba.njit("void(f4[:, ::1], f4, f4, f4, f4, b1, i8, i8, f4[:, :, :])", **_JIT)
def sne_band(depth, fx, fy, cx, cy, horizon_mask, r0, n, out):
    """The SNE estimator (steps 1-7 of :func:`psvdata.geometry.normals.sne_normals`) for the image rows
    ``r0 .. r0+n-1`` in one pass, angles by identities instead of trigonometry (issue 26, decision 2).

    Steps 1-5 repeat the published float32 operations in their order (inverse depth, gradients, the 8
    candidates ``nz_q = (nx dX + ny dY) / dZ``, normalised and summed with NaN -> 0; the normalisation
    multiplies by ``1 / |.|`` instead of dividing three times), a row at a time so that the loops over the
    columns vectorise. Steps 6-7 use ``phi = atan(ny / nx) + pi`` and ``theta = -atan(T)`` only through
    their cosines and sines, which are algebraic (:func:`_cos_sin_atan`):
    ``n = (sin(atan T) cos(atan r), sin(atan T) sin(atan r), cos(atan T))`` with ``r = ny / nx`` and
    ``T = -(Sx cos(atan r) + Sy sin(atan r)) / Sz``. Where ``|r| < 2^-8`` the sine of phi is near 0 and its
    sign decides step 7's flip: there phi is formed as published (float32 ``atan(r) + pi``). The normals
    agree with the published estimator's to float32 round-off (<= 1e-5 rad, tested on the real frames); a
    pixel whose 3x3 window holds an infinite inverse depth (the published ``F.conv2d`` gives NaN gradients
    there) and every NaN normal are exactly ``(0, 0, -1)``, as published.

    Args:
        depth: (H,W) float32 Z-depth in metres, 0 = invalid (NaN allowed); rows ``r0-1 .. r0+n`` are read.
        fx, fy, cx, cy: float32 intrinsics. horizon_mask: step 2's KITTI mask.
        r0, n: the band's first image row and its number of rows.
        out: (3,n,W) float32 output, the band's unit normals.
    """
    h, w = depth.shape
    a = max(0, r0 - 1)
    m = min(h, r0 + n + 1) - a
    off = r0 - a
    shape = (n + 2, w + 2)  # rows r0-1 .. r0+n, one zero pixel of padding around (padded row = row - r0 + 1)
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
        src, xr, yr, zr, dr, br = depth[a + k], X[i, 1:], Y[i, 1:], Z[i, 1:], D[i, 1:], bad[i, 1:]
        for j in range(w):
            z = src[j]
            y = z * (v - cy) / fx
            x = z * (np.float32(j) - cx) / fx
            above = horizon_mask and y <= zero
            z = zero if above else z
            y = zero if above else y
            z = zero if z != z else z
            d = one / z
            xr[j] = x
            yr[j] = y
            zr[j] = z
            dr[j] = d
            br[j] = np.uint8(abs(d) == np.inf)
    rows = np.empty((11, w), np.float32)  # one row's temporaries
    px, py, pxy, sx, sy, sz, cos_r, sin_r, cos_t, sin_t, t = (rows[0], rows[1], rows[2], rows[3], rows[4], rows[5],
                                                              rows[6], rows[7], rows[8], rows[9], rows[10])
    for r in range(n):
        i = r + 1
        d_left, d_right, d_up, d_down = D[i, :w], D[i, 2:], D[i - 1, 1:], D[i + 1, 1:]
        for j in range(w):
            px[j] = (d_right[j] - d_left[j]) * fx
            py[j] = (d_down[j] - d_up[j]) * fy
            pxy[j] = px[j] * px[j] + py[j] * py[j]
            sx[j] = zero
            sy[j] = zero
            sz[j] = zero
        xc, yc, zc = X[i, 1:], Y[i, 1:], Z[i, 1:]
        for q in range(8):  # the neighbours in the order of the published difference kernels
            iq, c0 = i + SNE_NEIGHBOURS[q, 0], 1 + SNE_NEIGHBOURS[q, 1]
            xq, yq, zq = X[iq, c0:], Y[iq, c0:], Z[iq, c0:]
            for j in range(w):
                nz = (px[j] * (xc[j] - xq[j]) + py[j] * (yc[j] - yq[j])) / (zc[j] - zq[j])
                inv = one / np.sqrt(pxy[j] + nz * nz)
                ux = px[j] * inv
                uy = py[j] * inv
                uz = nz * inv
                sx[j] += zero if ux != ux else ux
                sy[j] += zero if uy != uy else uy
                sz[j] += zero if uz != uz else uz
        for j in range(w):
            t[j] = py[j] / px[j]
        _cos_sin_atan(t, cos_r, sin_r)
        for j in range(w):
            if abs(t[j]) < SNE_SMALL_RATIO:  # rare: phi as published, for the sign of its sine
                phi = np.float64(np.float32(np.arctan(t[j])) + SNE_PI32)
                cos_r[j] = np.float32(-np.cos(phi))
                sin_r[j] = np.float32(-np.sin(phi))
        for j in range(w):
            t[j] = -(sx[j] * cos_r[j] + sy[j] * sin_r[j]) / sz[j]
        _cos_sin_atan(t, cos_t, sin_t)
        b_up, b_mid, b_down = bad[i - 1], bad[i], bad[i + 1]
        o0, o1, o2 = out[0, r], out[1, r], out[2, r]
        for j in range(w):
            poisoned = (b_up[j] | b_up[j + 1] | b_up[j + 2] | b_mid[j] | b_mid[j + 1] | b_mid[j + 2] | b_down[j]
                        | b_down[j + 1] | b_down[j + 2])
            nx_out = sin_t[j] * cos_r[j]
            ny_out = sin_t[j] * sin_r[j]
            invalid = poisoned != 0 or cos_t[j] != cos_t[j]
            sign = -one if ny_out > zero else one
            o0[j] = zero if invalid else nx_out * sign
            o1[j] = zero if invalid else ny_out * sign
            o2[j] = -one if invalid else cos_t[j] * sign


@numba.njit("void(i4[:, ::1], i8[::1], i8[::1], f4[::1], f4[:, ::1])", **_JIT)
def raster_delaunay(simplices, cols, rows, values, dense):
    """Scan-convert the triangles ``simplices`` of the points ``(cols, rows)`` with the
    exact integer edge functions and write each one's plane at its pixel centres (the per-triangle
    set-up fused in: no (T, 3) temporaries). Triangle t covers the pixel centres ``(c, r)`` with
    ``dy_e c <= dx_e (r - rj_e) + dy_e cj_e`` for its three edges e (counter-clockwise, closed); triangles
    are written in order, rows top to bottom, columns left to right, so where two share an edge the later
    one's value stays.

    Each triangle with non-zero area is oriented counter-clockwise (vertices 1 and 2 swapped where its
    signed area is negative); edge e runs from vertex ``(e + 1) % 3`` to ``(e + 2) % 3``; its plane is
    ``alpha c + beta r + gamma`` with ``alpha = -sum(z_e dy_e) / A``, ``beta = sum(z_e dx_e) / A``,
    ``gamma = sum(z_e (dy_e c_j - dx_e r_j)) / A`` (float64, summed in edge order).

    Args:
        simplices: (T,3) int32 vertex indices (``scipy.spatial.Delaunay(...).simplices``).
        cols, rows: (N,) int64 integer point coordinates inside the image.
        values: (N,) float32 value of each point.
        dense: (H,W) float32 output, written where a triangle covers a pixel centre (later triangles win).
    """
    w = dense.shape[1]
    vc = np.empty(3, np.int64)
    vr = np.empty(3, np.int64)
    z = np.empty(3, np.float64)
    dx = np.empty(3, np.int64)
    dy = np.empty(3, np.int64)
    cj = np.empty(3, np.int64)
    rj = np.empty(3, np.int64)
    for t in range(simplices.shape[0]):
        for v in range(3):
            p = simplices[t, v]
            vc[v] = cols[p]
            vr[v] = rows[p]
            z[v] = np.float64(values[p])
        area2 = (vc[1] - vc[0]) * (vr[2] - vr[0]) - (vr[1] - vr[0]) * (vc[2] - vc[0])
        if area2 == 0:
            continue
        if area2 < 0:
            vc[1], vc[2] = vc[2], vc[1]
            vr[1], vr[2] = vr[2], vr[1]
            z[1], z[2] = z[2], z[1]
            area2 = -area2
        for e in range(3):
            j = (e + 1) % 3
            k = (e + 2) % 3
            dx[e] = vc[k] - vc[j]
            dy[e] = vr[k] - vr[j]
            cj[e] = vc[j]
            rj[e] = vr[j]
        a = np.float64(area2)
        alpha = -(((z[0] * dy[0]) + z[1] * dy[1]) + z[2] * dy[2]) / a
        beta = (((z[0] * dx[0]) + z[1] * dx[1]) + z[2] * dx[2]) / a
        gamma = (((z[0] * (dy[0] * cj[0] - dx[0] * rj[0])) + z[1] * (dy[1] * cj[1] - dx[1] * rj[1]))
                 + z[2] * (dy[2] * cj[2] - dx[2] * rj[2])) / a
        r_lo = min(vr[0], min(vr[1], vr[2]))
        r_hi = max(vr[0], max(vr[1], vr[2]))
        for r in range(r_lo, r_hi + 1):
            lower = 0
            upper = w - 1
            empty = False
            for e in range(3):
                num = dx[e] * (r - rj[e]) + dy[e] * cj[e]
                d = dy[e]
                if d > 0:
                    upper = min(upper, num // d)
                elif d < 0:
                    lower = max(lower, -((-num) // d))
                elif num < 0:
                    empty = True
            if empty:
                continue
            for c in range(lower, upper + 1):
                dense[r, c] = alpha * c + beta * r + gamma


@numba.njit("i8(f4[:, ::1], i8[::1], i8[::1], f4[:, ::1])", **_JIT)
def finish_linear(dense, lo, hi, depth):
    """Densify's last step in place: 0 outside the hull (row r's columns ``lo[r] .. hi[r]``), the input
    value at valid pixels (``depth > 0``); hull pixels no triangle covered stay NaN.

    Args:
        dense: (H,W) float32 rasterised interpolant, NaN where no triangle covers a pixel centre.
        lo, hi: (H,) int64 hull column interval per row (empty where ``lo > hi``).
        depth: (H,W) float32 sparse depth, 0 = empty.

    Returns:
        The number of hull pixels left NaN.
    """
    h, w = dense.shape
    zero = np.float32(0.0)
    missed = 0
    for r in range(h):
        for c in range(w):
            if c < lo[r] or c > hi[r]:
                dense[r, c] = zero
            elif depth[r, c] > zero:
                dense[r, c] = depth[r, c]
            elif dense[r, c] != dense[r, c]:
                missed += 1
    return missed


@numba.njit(["void(f4[:, :], f8[:, ::1], f4[:, ::1])", "void(f8[:, :], f8[:, ::1], f4[:, ::1])"], **_JIT)
def project_nearest(points, matrix, depth):
    """Sparse depth of a scan: each point in front (``z > 0``) goes to pixel ``floor(u + 0.5), floor(v + 0.5)``.

    Args:
        points: (N,3) or (N,4) float32 or float64 velodyne points in metres, any strides (a 4th column
            is ignored).
        matrix: (3,4) float64 velodyne -> image matrix; ``(u z, v z, z) = M [x, y, z, 1]``.
        depth: (H,W) float32 output: the nearest z of the points in each pixel (rounded from float64,
            which commutes with the minimum), 0 where none landed.
    """
    h, w = depth.shape
    depth[:] = np.float32(np.inf)
    for i in range(points.shape[0]):
        x = np.float64(points[i, 0])
        y = np.float64(points[i, 1])
        z = np.float64(points[i, 2])
        d = matrix[2, 0] * x + matrix[2, 1] * y + matrix[2, 2] * z + matrix[2, 3]
        if not d > 0:
            continue
        col = np.floor((matrix[0, 0] * x + matrix[0, 1] * y + matrix[0, 2] * z + matrix[0, 3]) / d + 0.5)
        row = np.floor((matrix[1, 0] * x + matrix[1, 1] * y + matrix[1, 2] * z + matrix[1, 3]) / d + 0.5)
        d32 = np.float32(d)
        if 0 <= col < w and 0 <= row < h and d32 < depth[int(row), int(col)]:
            depth[int(row), int(col)] = d32
    for r in range(h):
        for c in range(w):
            if depth[r, c] == np.inf:
                depth[r, c] = np.float32(0.0)
