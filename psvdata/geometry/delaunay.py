"""Delaunay triangulation of integer pixel centres (issue 26, decision 1), for the linear densification.

A sweep-hull triangulation with Lawson flips (the algorithm of Mapbox's ``delaunator``, written here in
numba for integer points): the points are inserted in increasing distance from the circumcentre of a seed
triangle; each new point lies outside the current hull, is joined to every hull edge it sees, and the new
edges are flipped until every triangle's circumcircle is empty. The predicates (orientation and
in-circle) are evaluated **exactly** in int64 arithmetic, which holds for coordinates below
:data:`MAX_COORD` (in-circle terms stay under 2**63), so the result is a valid Delaunay triangulation
however many points are collinear or cocircular, as the pixel grid of a LiDAR scan makes them.

Tie-break (decided here, tested in ``tests/test_geometry_delaunay.py``): where four or more points are
cocircular the triangulation is not unique; an edge is flipped only when the opposite point lies strictly
inside the circumcircle, so the choice is the one the insertion order reaches first. That order is the
stable sort of the float64 distances to the seed circumcentre (ties by point index), computed with IEEE
operations only, so the choice is the same on every run and machine. Where the triangulation is unique
it is Qhull's (``scipy.spatial.Delaunay``) up to the order of the triangles.

It is 10-20x faster than Qhull on a scan's 18 600 pixel centres, where Qhull's merging of the thousands of
cocircular facets dominates. Should an input ever leave a point uninserted (not seen on any scan; a
safety net, not a mode), :func:`delaunay_triangles` falls back to Qhull.
"""

from __future__ import annotations

import math

import numba
import numpy as np

MAX_COORD = 29_000
"""Largest coordinate spread for which the exact int64 in-circle test cannot overflow (12 d^4 < 2^63)."""

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


def delaunay_triangles(cols: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Delaunay triangles of the distinct integer points ``(cols, rows)``.

    Args:
        cols, rows: (N,) integer coordinates (pixel centres), N >= 3, distinct points, spread < MAX_COORD.

    Returns:
        (T,3) int32 vertex indices of the triangles (orientation not fixed), T = 0 when every point is
        on one line.
    """
    x = np.ascontiguousarray(cols, dtype=np.int64)
    y = np.ascontiguousarray(rows, dtype=np.int64)
    if x.size < 3:
        return np.zeros((0, 3), np.int32)
    x0, y0 = x.min(), y.min()
    if max(x.max() - x0, y.max() - y0) >= MAX_COORD:
        raise ValueError(f"delaunay: coordinates span more than {MAX_COORD} (exact int64 predicates would overflow)")
    x, y = x - x0, y - y0
    seed = _seed(x, y)
    if seed[0] < 0:
        return np.zeros((0, 3), np.int32)
    i0, i1, i2 = seed
    cx, cy = _circumcentre(float(x[i0]), float(y[i0]), float(x[i1]), float(y[i1]), float(x[i2]), float(y[i2]))
    dist = (x.astype(np.float64) - cx) ** 2 + (y.astype(np.float64) - cy) ** 2
    order = np.argsort(dist, kind="stable").astype(np.int64)
    triangles, skipped = _sweep(x, y, order, i0, i1, i2, cx, cy)
    if skipped:
        from scipy.spatial import Delaunay

        return Delaunay(np.stack([x, y], axis=1).astype(np.float64)).simplices.astype(np.int32)
    return triangles.reshape(-1, 3)


def _circumcentre(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> tuple[float, float]:
    dx, dy, ex, ey = bx - ax, by - ay, cx - ax, cy - ay
    bl, cl = dx * dx + dy * dy, ex * ex + ey * ey
    d = 0.5 / (dx * ey - dy * ex)
    return ax + (ey * bl - dy * cl) * d, ay + (dx * cl - ex * bl) * d


@numba.njit("i8(i8[::1], i8[::1], i8, i8, i8)", **_JIT)
def _ccw(x, y, p, q, r):
    """Twice the signed area of the triangle (p, q, r): > 0 counter-clockwise, 0 collinear (exact)."""
    return (x[q] - x[p]) * (y[r] - y[p]) - (y[q] - y[p]) * (x[r] - x[p])


@numba.njit("b1(i8[::1], i8[::1], i8, i8, i8, i8)", **_JIT)
def _in_circle(x, y, a, b, c, p):
    """Whether ``p`` lies strictly inside the circumcircle of the clockwise triangle (a, b, c) (exact)."""
    dx, dy = x[a] - x[p], y[a] - y[p]
    ex, ey = x[b] - x[p], y[b] - y[p]
    fx, fy = x[c] - x[p], y[c] - y[p]
    ap, bp, cp = dx * dx + dy * dy, ex * ex + ey * ey, fx * fx + fy * fy
    return dx * (ey * cp - bp * fy) - dy * (ex * cp - bp * fx) + ap * (ex * fy - ey * fx) < 0


@numba.njit("UniTuple(i8, 3)(i8[::1], i8[::1])", **_JIT)
def _seed(x, y):
    """The seed triangle: the point nearest the bounding box centre, its nearest point, and the third point
    of the smallest circumcircle with them; (-1, -1, -1) when every point is on one line."""
    n = x.shape[0]
    mx = (x.min() + x.max()) / 2.0
    my = (y.min() + y.max()) / 2.0
    i0 = 0
    best = np.inf
    for i in range(n):
        d = (x[i] - mx) ** 2 + (y[i] - my) ** 2
        if d < best:
            i0, best = i, d
    i1 = -1
    best_d = np.int64(-1)
    for i in range(n):
        if i != i0:
            d = (x[i] - x[i0]) ** 2 + (y[i] - y[i0]) ** 2
            if best_d < 0 or d < best_d:
                i1, best_d = i, d
    i2 = -1
    best = np.inf
    for i in range(n):
        if i == i0 or i == i1:
            continue
        dx, dy = float(x[i1] - x[i0]), float(y[i1] - y[i0])
        ex, ey = float(x[i] - x[i0]), float(y[i] - y[i0])
        cross = (x[i1] - x[i0]) * (y[i] - y[i0]) - (y[i1] - y[i0]) * (x[i] - x[i0])
        if cross == 0:
            continue
        bl, cl = dx * dx + dy * dy, ex * ex + ey * ey
        d = 0.5 / float(cross)
        ux, uy = (ey * bl - dy * cl) * d, (dx * cl - ex * bl) * d
        r = ux * ux + uy * uy
        if r < best:
            i2, best = i, r
    if i2 < 0:
        return -1, -1, -1
    if _ccw(x, y, i0, i1, i2) > 0:  # the triangles are kept clockwise (ccw < 0), as delaunator keeps them
        i1, i2 = i2, i1
    return i0, i1, i2


@numba.njit("i8(f8, f8, f8, f8, i8)", **_JIT)
def _hash_key(px, py, cx, cy, size):
    """Bucket of a point's pseudo-angle around the centre, in ``0 .. size-1``."""
    dx, dy = px - cx, py - cy
    s = abs(dx) + abs(dy)
    p = dx / s if s > 0 else 0.0
    angle = (3.0 - p if dy > 0 else 1.0 + p) / 4.0
    return np.int64(math.floor(angle * size)) % size


@numba.njit("i8(i4[::1], i8, i8)", **_JIT)
def _link(halfedges, a, b):
    halfedges[a] = b
    if b != -1:
        halfedges[b] = a
    return 0


@numba.njit("i8(i4[::1], i4[::1], i8, i8, i8, i8, i8, i8, i8)", **_JIT)
def _add_triangle(triangles, halfedges, t, i0, i1, i2, a, b, c):
    triangles[t] = i0
    triangles[t + 1] = i1
    triangles[t + 2] = i2
    _link(halfedges, t, a)
    _link(halfedges, t + 1, b)
    _link(halfedges, t + 2, c)
    return t


@numba.njit("i8(i8[::1], i8[::1], i4[::1], i4[::1], i4[::1], i4[::1], i4[::1], i8, i8)", **_JIT)
def _legalise(x, y, triangles, halfedges, hull_tri, hull_prev, stack, a, hull_start):
    """Flip the edge ``a`` and the edges behind it until their triangles' circumcircles are empty; returns
    the half-edge of the last triangle's outgoing edge (delaunator's ``_legalize``)."""
    i = 0
    ar = 0
    while True:
        b = halfedges[a]
        a0 = a - a % 3
        ar = a0 + (a + 2) % 3
        if b == -1:
            if i == 0:
                break
            i -= 1
            a = stack[i]
            continue
        b0 = b - b % 3
        al = a0 + (a + 1) % 3
        bl = b0 + (b + 2) % 3
        p0, pr, pl, p1 = triangles[ar], triangles[a], triangles[al], triangles[bl]
        if _in_circle(x, y, p0, pr, pl, p1):
            triangles[a] = p1
            triangles[b] = p0
            hbl = halfedges[bl]
            if hbl == -1:  # the flipped edge was on the hull: point the hull at the new triangle
                e = hull_start
                while True:
                    if hull_tri[e] == bl:
                        hull_tri[e] = a
                        break
                    e = hull_prev[e]
                    if e == hull_start:
                        break
            _link(halfedges, a, hbl)
            _link(halfedges, b, halfedges[ar])
            _link(halfedges, ar, bl)
            if i < stack.shape[0]:
                stack[i] = b0 + (b + 1) % 3
                i += 1
        else:
            if i == 0:
                break
            i -= 1
            a = stack[i]
    return ar


@numba.njit("Tuple((i4[::1], i8))(i8[::1], i8[::1], i8[::1], i8, i8, i8, f8, f8)", **_JIT)
def _sweep(x, y, order, i0, i1, i2, cx, cy):
    """Insert the points in ``order`` around the seed triangle (i0, i1, i2); returns the flat (3T,) int32
    triangle array and the number of points that could not be inserted (0 on valid input)."""
    n = x.shape[0]
    max_triangles = max(2 * n - 5, 1)
    triangles = np.empty(3 * max_triangles, np.int32)
    halfedges = np.full(3 * max_triangles, -1, np.int32)
    stack = np.empty(3 * max_triangles, np.int32)
    hull_prev = np.zeros(n, np.int32)
    hull_next = np.zeros(n, np.int32)
    hull_tri = np.zeros(n, np.int32)
    size = max(int(math.ceil(math.sqrt(n))), 1)
    hull_hash = np.full(size, -1, np.int64)
    hull_start = i0
    hull_next[i0] = i1
    hull_prev[i2] = i1
    hull_next[i1] = i2
    hull_prev[i0] = i2
    hull_next[i2] = i0
    hull_prev[i1] = i0
    hull_tri[i0], hull_tri[i1], hull_tri[i2] = 0, 1, 2
    for s in (i0, i1, i2):
        hull_hash[_hash_key(float(x[s]), float(y[s]), cx, cy, size)] = s
    _add_triangle(triangles, halfedges, 0, i0, i1, i2, -1, -1, -1)
    count = 3
    skipped = 0
    for k in range(n):
        i = order[k]
        if i == i0 or i == i1 or i == i2:
            continue
        key = _hash_key(float(x[i]), float(y[i]), cx, cy, size)
        start = 0
        for j in range(size):
            start = hull_hash[(key + j) % size]
            if start != -1 and start != hull_next[start]:
                break
        start = hull_prev[start]
        e = start
        while True:  # the first hull edge e -> next that the point sees
            q = hull_next[e]
            if _ccw(x, y, i, e, q) > 0:
                break
            e = q
            if e == start:
                e = -1
                break
        if e == -1:
            skipped += 1
            continue
        t = _add_triangle(triangles, halfedges, count, e, i, hull_next[e], -1, -1, hull_tri[e])
        count += 3
        hull_tri[i] = _legalise(x, y, triangles, halfedges, hull_tri, hull_prev, stack, t + 2, hull_start)
        hull_tri[e] = t
        nxt = hull_next[e]
        while True:  # walk forward along the hull, joining every edge the point sees
            q = hull_next[nxt]
            if _ccw(x, y, i, nxt, q) <= 0:
                break
            t = _add_triangle(triangles, halfedges, count, nxt, i, q, hull_tri[i], -1, hull_tri[nxt])
            count += 3
            hull_tri[i] = _legalise(x, y, triangles, halfedges, hull_tri, hull_prev, stack, t + 2, hull_start)
            hull_next[nxt] = nxt  # removed from the hull
            nxt = q
        if e == start:  # and backward
            while True:
                q = hull_prev[e]
                if _ccw(x, y, i, q, e) <= 0:
                    break
                t = _add_triangle(triangles, halfedges, count, q, i, e, -1, hull_tri[e], hull_tri[q])
                count += 3
                _legalise(x, y, triangles, halfedges, hull_tri, hull_prev, stack, t + 2, hull_start)
                hull_tri[q] = t
                hull_next[e] = e
                e = q
        hull_start = e
        hull_prev[i] = e
        hull_next[e] = i
        hull_prev[nxt] = i
        hull_next[i] = nxt
        hull_hash[key] = i
        hull_hash[_hash_key(float(x[e]), float(y[e]), cx, cy, size)] = e
    return triangles[:count].copy(), skipped
