"""The integer Delaunay triangulation of the linear densification (issue 26, decision 1).

Validity is checked here independently of the kernel: a triangulation of the points' convex hull (every
triangle non-degenerate and of one orientation, each interior edge shared by exactly two triangles, the
areas summing to the hull's) whose every interior edge is locally Delaunay, which by Lawson's theorem
makes it a Delaunay triangulation. The in-circle determinant is evaluated here in Python integers
(exact, a different formula from the kernel's). Where the triangulation is unique, it must be Qhull's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from psvdata.geometry import delaunay, lidar_to_depth
from psvdata.geometry.delaunay import MAX_COORD, delaunay_triangles


def _orient(p, q, r) -> int:
    return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])


def _in_circle(a, b, c, d) -> int:
    """> 0 when d is strictly inside the circle through the counter-clockwise a, b, c (exact)."""
    rows = [(p[0] - d[0], p[1] - d[1]) for p in (a, b, c)]
    m = [(u, v, u * u + v * v) for u, v in rows]
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))


def _hull_area2(points: list[tuple[int, int]]) -> int:
    """Twice the area of the convex hull (monotone chain, exact)."""
    pts = sorted(set(points))
    lower: list[tuple[int, int]] = []
    upper: list[tuple[int, int]] = []
    for seq, chain in ((pts, lower), (reversed(pts), upper)):
        for p in seq:
            while len(chain) >= 2 and _orient(chain[-2], chain[-1], p) <= 0:
                chain.pop()
            chain.append(p)
    hull = lower[:-1] + upper[:-1]
    return sum(hull[i][0] * hull[(i + 1) % len(hull)][1] - hull[(i + 1) % len(hull)][0] * hull[i][1]
               for i in range(len(hull)))


def assert_valid_delaunay(cols: np.ndarray, rows: np.ndarray, triangles: np.ndarray) -> int:
    """Assert ``triangles`` is a Delaunay triangulation of the points; returns the number of interior edges
    whose quad is cocircular (0 where the triangulation is unique)."""
    pts = [(int(c), int(r)) for c, r in zip(cols, rows, strict=True)]
    tris = [tuple(int(v) for v in t) for t in triangles]
    oriented = []
    for a, b, c in tris:
        area = _orient(pts[a], pts[b], pts[c])
        assert area != 0, "a degenerate triangle"
        oriented.append((a, b, c) if area > 0 else (a, c, b))
    assert sum(_orient(pts[a], pts[b], pts[c]) for a, b, c in oriented) == _hull_area2(pts), "not the hull's area"
    opposite: dict[tuple[int, int], int] = {}
    for a, b, c in oriented:
        for u, v, w in ((a, b, c), (b, c, a), (c, a, b)):
            assert (u, v) not in opposite, "a directed edge twice: overlapping triangles"
            opposite[(u, v)] = w
    assert {v for t in tris for v in t} == set(range(len(pts))), "a point left out"
    ties = 0
    for (u, v), w in opposite.items():
        if (v, u) in opposite:
            s = _in_circle(pts[u], pts[v], pts[w], pts[opposite[(v, u)]])
            assert s <= 0, f"edge {u}-{v} is not locally Delaunay"
            ties += s == 0
    return ties // 2


def _canonical(triangles: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(sorted(int(v) for v in t)) for t in triangles}


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 20_000), st.integers(0, 20_000)), min_size=3, max_size=120, unique=True))
def test_general_position_equals_qhull(points):
    cols, rows = (np.array(v, dtype=np.int64) for v in zip(*points, strict=True))
    triangles = delaunay_triangles(cols, rows)
    if len(triangles) == 0:
        assert np.all([_orient(points[0], points[1], p) == 0 for p in points])
        return
    ties = assert_valid_delaunay(cols, rows, triangles)
    qhull = Delaunay(np.stack([cols, rows], 1).astype(float))
    if ties == 0 and len(qhull.coplanar) == 0:  # unique, and Qhull kept every point: Qhull's triangles
        assert _canonical(triangles) == _canonical(qhull.simplices)


@pytest.mark.parametrize("seed", range(6))
def test_pixel_grids_with_many_ties_give_a_valid_delaunay(seed):
    """Small grids (most quads cocircular), full lattices and lines with a point off them."""
    rng = np.random.default_rng(seed)
    h, w = rng.integers(3, 40, 2)
    keep = rng.random((h, w)) < [0.05, 0.2, 0.5, 0.9, 1.0, 0.3][seed]
    rows, cols = np.nonzero(keep)
    if rows.size < 3:
        return
    triangles = delaunay_triangles(cols, rows)
    if len(triangles):
        assert assert_valid_delaunay(cols, rows, triangles) >= 0
    np.testing.assert_array_equal(delaunay_triangles(cols, rows), triangles)  # the same on every run


def test_collinear_points_have_no_triangle_and_one_off_the_line_fans():
    cols, rows = np.arange(10), 2 * np.arange(10)
    assert delaunay_triangles(cols, rows).shape == (0, 3)
    triangles = delaunay_triangles(np.append(cols, 0), np.append(rows, 5))
    assert len(triangles) == 9
    assert_valid_delaunay(np.append(cols, 0), np.append(rows, 5), triangles)


def test_refuses_coordinates_whose_predicates_would_overflow():
    with pytest.raises(ValueError, match="span more than"):
        delaunay_triangles(np.array([0, MAX_COORD, 0]), np.array([0, 0, 5]))


def test_an_uninserted_point_falls_back_to_qhull(monkeypatch):
    rng = np.random.default_rng(1)
    pts = np.unique(rng.integers(0, 1000, (50, 2)), axis=0)
    real_sweep = delaunay._sweep
    monkeypatch.setattr(delaunay, "_sweep", lambda *a: (real_sweep(*a)[0], 1))
    triangles = delaunay_triangles(pts[:, 0], pts[:, 1])
    expected = Delaunay(pts.astype(float)).simplices
    assert _canonical(triangles) == _canonical(expected)


def test_real_scan_pixel_centres_give_a_valid_delaunay(real_data: Path):
    """A real HDL-64E scan projected at the KITTI size: 18 600 pixel centres, thousands of cocircular quads."""
    from psvdata.readers.kitti import read_kitti_calib, read_velodyne

    root = real_data / "kitti_object" / "training"
    calib = read_kitti_calib(root / "calib" / "000001.txt")
    sparse = lidar_to_depth(read_velodyne(root / "velodyne" / "000001.bin"), calib.P2.reshape(3, 4),
                            calib.R0_rect.reshape(3, 3), calib.Tr_velo_to_cam.reshape(3, 4), 375, 1242)
    rows, cols = np.nonzero(sparse)
    triangles = delaunay_triangles(cols, rows)
    ties = assert_valid_delaunay(cols, rows, triangles)
    assert ties > 1000  # the reason it is not unique, and why Qhull's choice is not required
