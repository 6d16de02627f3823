"""Fused numba kernels of the geometry hot paths (compiled on first use, cached on disk).

The SNE and densification kernels repeat the float operations of the torch / numpy code they replace
in the same order and precision (float32 where that code is float32, no fast-math, no fused
multiply-add), so results are bit-identical; the tests compare them. Square roots and angles are left
to torch: on CPU torch takes them from MKL's vector math library, whose float32 results are not always
the correctly rounded ones that numba would give. The projection kernel applies data-spec section 1's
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
SNE_NEIGHBOURS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)], np.int64)


@numba.njit("i8(f4[:, ::1], f4, f4, f4, f4, b1, i8, i8, i4[::1], f4[::1], f4[::1], f4[::1], f4[::1], f4[::1])", **_JIT)
def sne_candidates(depth, fx, fy, cx, cy, horizon_mask, r0, n, live, nx, ny, ratio, nz, sq):
    """SNE steps 1-5 up to the square roots, for the rows ``r0 .. r0+n-1`` of ``depth``, kept only at the
    pixels that can be valid.

    A pixel whose 3x3 window of the inverse depth holds an infinity has NaN gradients (the published
    ``F.conv2d`` multiplies ``inf * 0``), so its normal is invalid whatever follows; the others ("live")
    are written in scan order to the first ``count`` entries of the outputs.

    Args:
        depth: (H,W) float32 Z-depth in metres, 0 = invalid (NaN allowed); rows ``r0-1 .. r0+n`` are read.
        fx, fy, cx, cy: float32 intrinsics. horizon_mask: step 2's KITTI mask.
        r0, n: the band's first image row and its number of rows.
        live: (n*W,) int32 output: flat index ``r * W + j`` in the band of each live pixel.
        nx, ny: (n*W,) float32 outputs ``fx Gu``, ``fy Gv``; ratio: (n*W,) ``ny / nx`` (phi's atan argument).
        nz, sq: (8*n*W,) float32 outputs, 8 per live pixel in the neighbour order: ``nz_q`` and
            ``nx^2 + ny^2 + nz_q^2`` (whose square roots torch takes: its float32 sqrt is the published one,
            which is not always the correctly rounded value that numba would give).

    Returns:
        count: the number of live pixels.
    """
    h, w = depth.shape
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
    count = 0
    for r in range(n):
        i = r + 1
        for j in range(w):
            c = j + 1
            if (bad[i - 1, c - 1] | bad[i - 1, c] | bad[i - 1, c + 1] | bad[i, c - 1] | bad[i, c]
                    | bad[i, c + 1] | bad[i + 1, c - 1] | bad[i + 1, c] | bad[i + 1, c + 1]):
                continue
            px = (D[i, c + 1] - D[i, c - 1]) * fx
            py = (D[i + 1, c] - D[i - 1, c]) * fy
            pxy = px * px + py * py
            for q in range(8):  # the neighbours in the order of the published difference kernels
                di = SNE_NEIGHBOURS[q, 0]
                dj = SNE_NEIGHBOURS[q, 1]
                dz = Z[i, c] - Z[i + di, c + dj]
                z = (px * (X[i, c] - X[i + di, c + dj]) + py * (Y[i, c] - Y[i + di, c + dj])) / dz
                nz[8 * count + q] = z
                sq[8 * count + q] = pxy + z * z
            live[count] = r * w + j
            nx[count] = px
            ny[count] = py
            ratio[count] = py / px
            count += 1
    return count


@numba.njit("void(f4[::1], f4[::1], f4[::1], f4[::1], f4[::1], f4[::1], f4[::1])", **_JIT)
def sne_sums(nx, ny, nz, norm, sum_x, sum_y, sum_z):
    """SNE step 5: sum over the 8 neighbours of the unit candidates ``(nx, ny, nz_q) / norm_q``, NaN -> 0.

    Args:
        nx, ny: (count,) float32. nz, norm: (8*count,) float32, 8 per pixel. sum_x, sum_y, sum_z: (count,)
            float32 outputs.
    """
    zero = np.float32(0.0)
    for k in range(nx.shape[0]):
        sx = zero
        sy = zero
        sz = zero
        for q in range(8):
            d = norm[8 * k + q]
            ux = nx[k] / d
            uy = ny[k] / d
            uz = nz[8 * k + q] / d
            sx += zero if ux != ux else ux
            sy += zero if uy != uy else uy
            sz += zero if uz != uz else uz
        sum_x[k] = sx
        sum_y[k] = sy
        sum_z[k] = sz


@numba.njit("void(f4[::1], f4[::1], f4[::1], f4[::1], f4[::1], f4[::1])", **_JIT)
def sne_tangent(sum_x, sum_y, sum_z, cos_phi, sin_phi, out):
    """SNE step 6: ``out = (Sx cos(phi) + Sy sin(phi)) / Sz`` (the argument of theta's atan); all (count,)."""
    for k in range(out.shape[0]):
        out[k] = (sum_x[k] * cos_phi[k] + sum_y[k] * sin_phi[k]) / sum_z[k]


@numba.njit("void(i4[::1], f4[::1], f4[::1], f4[::1], f4[::1], f4[:, :, :])", **_JIT)
def sne_finish(live, sin_t, cos_t, cos_phi, sin_phi, out):
    """SNE steps 6-7: ``n = (sin t cos p, sin t sin p, cos t)``, NaN -> (0, 0, -1), flipped where ``ny > 0``.

    Args:
        live: (count,) int32 flat band index of each live pixel (:func:`sne_sums`).
        sin_t, cos_t, cos_phi, sin_phi: (count,) float32 at the live pixels.
        out: (3,n,W) float32 output; every pixel that is not live is invalid, ``(0, 0, -1)``.
    """
    w = out.shape[2]
    zero = np.float32(0.0)
    one = np.float32(1.0)
    out[0] = zero
    out[1] = zero
    out[2] = -one
    for k in range(live.shape[0]):
        r = live[k] // w
        j = live[k] - r * w
        cz = cos_t[k]
        invalid = cz != cz
        cx = zero if invalid else sin_t[k] * cos_phi[k]
        cy = zero if invalid else sin_t[k] * sin_phi[k]
        cz = -one if invalid else cz
        sign = -one if cy > zero else one
        out[0, r, j] = cx * sign
        out[1, r, j] = cy * sign
        out[2, r, j] = cz * sign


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
