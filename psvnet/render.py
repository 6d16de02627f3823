"""Differentiable soft rasteriser of a navigable region (Net-II's decoder D2), plain PyTorch, CPU and GPU.

The region is the closed polygon ``polyline (T vertices, left to right) + auxiliary points (right to
left along the bottom border)``. A pixel's value is ``sigmoid(sd / tau)`` with ``sd`` its signed
distance (pixels, > 0 inside) to the region boundary and ``tau`` the temperature in pixels: the 2D form
of SoftRas. Two modes:

* ``"polygon"`` (default): one signed distance to the whole polygon boundary.
* ``"triangles"`` (the paper's route): Delaunay triangulation of polyline + auxiliary points (scipy,
  on detached coordinates), triangle selection (a triangle is kept when its centroid lies inside the
  polygon: Delaunay covers the convex hull), soft per-triangle masks ``D_t = sigmoid(sd_t / tau)``
  combined by the probabilistic union ``1 - prod_t (1 - D_t)`` (computed as
  ``1 - exp(-sum_t softplus(sd_t / tau))``). Interior triangle edges leave a faint seam of value
  ``1 - (1 - D)(1 - D') ~ 0.75`` at soft temperatures: a property of the paper's route.

Default "by measurement" (``psvnet bench``, 2 CPU threads, 384x1248, 30 + 3 vertices, tau 1 px,
forward + backward): polygon 0.012 s, triangles 0.057 s, naive all-edges polygon 0.88 s. Fitting a
target region by gradient descent on the vertices (tests/test_render.py, 150 Adam steps): polygon
IoU 0.998 at tau 1 and 2; triangles 0.996 at tau 0.5 but 0.978 at tau 1 and 0.92 at tau 2 (the
seams bias the fit, and with x free they pull vertices sideways). So ``polygon`` is the default and
``triangles`` is kept for faithfulness to the paper.

Speed: only pixels within ``band * tau`` pixels of an edge need a distance. Those (edge, pixel)
pairs are enumerated row by row from each edge's capsule (no all-pixels x all-edges tensor), their
squared distances computed with autograd and reduced per pixel (``scatter_reduce amin``); every other
pixel takes its hard inside/outside value (error <= ``sigmoid(-band)``, 3.4e-4 at band 8) from a
scan-line parity test (histogram of edge crossings + cumulative sum). :func:`render_polygon_naive`
is the all-edges reference for tests and the benchmark.

Coordinates: pixel centres are at integer (x, y) = (column, row); the image covers
``[-0.5, W - 0.5] x [-0.5, H - 0.5]``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import Delaunay

Mode = Literal["polygon", "triangles"]
_EPS = 1e-12


def auxiliary_points(size: tuple[int, int], n: int = 3, margin: float = 0.0, *, dtype: torch.dtype = torch.float32,
                     device: torch.device | str = "cpu") -> torch.Tensor:
    """Fixed auxiliary vertices on the bottom border, from the bottom-right to the bottom-left corner.

    Args:
        size: image (H, W) in pixels.
        n: number of points (>= 2: both bottom corners, evenly spaced in between).
        margin: distance in pixels outside the image border (so the soft edge of the fixed bottom
            border does not dim the bottom rows; the corners move out by ``margin`` too).

    Returns:
        (n, 2) tensor of (x, y) pixel coordinates.
    """
    if n < 2:
        raise ValueError(f"need at least the two bottom corners as auxiliary points, got n={n}")
    h, w = size
    xs = torch.linspace(w - 0.5 + margin, -0.5 - margin, n, dtype=dtype, device=device)
    return torch.stack([xs, torch.full_like(xs, h - 0.5 + margin)], dim=1)


def close_region(polyline: torch.Tensor, aux: torch.Tensor) -> torch.Tensor:
    """Polygon of the region: (B, T, 2) polyline then the (A, 2) auxiliary points -> (B, T + A, 2)."""
    if polyline.ndim != 3 or polyline.shape[-1] != 2:
        raise ValueError(f"polyline must be (B, T, 2), got {tuple(polyline.shape)}")
    return torch.cat([polyline, aux.to(polyline).expand(polyline.shape[0], -1, -1)], dim=1)


# ------------------------------------------------------------------------------------------------
# geometry helpers (vectorised over edges / pairs)
# ------------------------------------------------------------------------------------------------
def _segment_d2(px: torch.Tensor, py: torch.Tensor, ax: torch.Tensor, ay: torch.Tensor, bx: torch.Tensor,
                by: torch.Tensor) -> torch.Tensor:
    """Squared distance from points (px, py) to segments a-b (all broadcast together)."""
    ex, ey = bx - ax, by - ay
    wx, wy = px - ax, py - ay
    t = ((wx * ex + wy * ey) / (ex * ex + ey * ey).clamp_min(_EPS)).clamp(0.0, 1.0)
    dx, dy = wx - t * ex, wy - t * ey
    return dx * dx + dy * dy


def _crossing_x(ax: torch.Tensor, ay: torch.Tensor, bx: torch.Tensor, by: torch.Tensor, y: torch.Tensor,
                invalid: float) -> torch.Tensor:
    """x where edge a-b crosses the row y (half-open rule ``(ay > y) != (by > y)``), else ``invalid``."""
    crosses = (ay > y) != (by > y)
    dy = torch.where(crosses, by - ay, torch.ones_like(by))
    return torch.where(crosses, ax + (y - ay) * (bx - ax) / dy, torch.full_like(ax, invalid))


def _column_of(x: torch.Tensor, w: int) -> torch.Tensor:
    """First integer column strictly right of x (``px > x``), clamped to [0, W]."""
    return (torch.floor(x) + 1).clamp(0, w).long()


def _band_pairs(ax: torch.Tensor, ay: torch.Tensor, bx: torch.Tensor, by: torch.Tensor, size: tuple[int, int],
                radius: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """All (edge, row, column) with pixel centre within ``radius`` of the edge (detached, exact filter).

    Rows are enumerated per edge over its y-extent +- radius; in each row the columns cover the
    x-extent of the part of the segment within the slab [y - r, y + r], widened by r (a superset of
    the capsule's row section), then pairs farther than ``radius`` are dropped.
    """
    h, w = size
    dev = ax.device
    ymin, ymax = torch.minimum(ay, by), torch.maximum(ay, by)
    y0 = torch.ceil(ymin - radius).clamp_min(0).long()
    y1 = torch.floor(ymax + radius).clamp_max(h - 1).long()
    ny = (y1 - y0 + 1).clamp_min(0)
    edge = torch.repeat_interleave(torch.arange(ax.numel(), device=dev), ny)
    start = torch.cumsum(ny, 0) - ny
    y = y0[edge] + torch.arange(edge.numel(), device=dev) - start[edge]
    ea, eb, ex, ey = ay[edge], by[edge], ax[edge], bx[edge]
    yf = y.to(ax.dtype)
    flat = (eb - ea).abs() < 1e-9
    den = torch.where(flat, torch.ones_like(ea), eb - ea)
    ta, tb = (yf - radius - ea) / den, (yf + radius - ea) / den
    lo = torch.where(flat, torch.zeros_like(ta), torch.minimum(ta, tb).clamp(0, 1))
    hi = torch.where(flat, torch.ones_like(ta), torch.maximum(ta, tb).clamp(0, 1))
    xa, xb = ex + lo * (ey - ex), ex + hi * (ey - ex)
    x0 = torch.ceil(torch.minimum(xa, xb) - radius).clamp_min(0).long()
    x1 = torch.floor(torch.maximum(xa, xb) + radius).clamp_max(w - 1).long()
    nx = (x1 - x0 + 1).clamp_min(0)
    row = torch.repeat_interleave(torch.arange(edge.numel(), device=dev), nx)
    start = torch.cumsum(nx, 0) - nx
    px = x0[row] + torch.arange(row.numel(), device=dev) - start[row]
    e, py = edge[row], y[row]
    d2 = _segment_d2(px.to(ax.dtype), py.to(ax.dtype), ax[e], ay[e], bx[e], by[e])
    keep = d2 < radius * radius
    return e[keep], py[keep], px[keep]


def _edges(vertices: torch.Tensor, index_a: torch.Tensor, index_b: torch.Tensor) -> tuple[torch.Tensor, ...]:
    a, b = vertices[index_a], vertices[index_b]
    return a[:, 0], a[:, 1], b[:, 0], b[:, 1]


def _check(polygon: torch.Tensor, size: tuple[int, int], tau: float) -> None:
    if polygon.ndim != 3 or polygon.shape[-1] != 2 or polygon.shape[1] < 3:
        raise ValueError(f"polygon must be (B, N >= 3, 2), got {tuple(polygon.shape)}")
    if len(size) != 2 or min(size) < 1:
        raise ValueError(f"size must be (H, W) with positive entries, got {size}")
    if not tau > 0:
        raise ValueError(f"renderer temperature tau must be > 0 pixels, got {tau}")
    if not torch.isfinite(polygon).all():
        raise ValueError("polygon vertices must be finite (a NaN or inf vertex reached the renderer)")


# ------------------------------------------------------------------------------------------------
# polygon mode
# ------------------------------------------------------------------------------------------------
def rasterize_polygon(polygon: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Hard inside test (even-odd rule at pixel centres) of (B, N, 2) polygons -> (B, H, W) bool."""
    h, w = size
    b, n, _ = polygon.shape
    with torch.no_grad():
        p = polygon.detach()
        q = p.roll(-1, dims=1)
        rows = torch.arange(h, device=p.device, dtype=p.dtype).view(1, h, 1)
        xc = _crossing_x(p[:, None, :, 0], p[:, None, :, 1], q[:, None, :, 0], q[:, None, :, 1], rows, float(w))
        hist = torch.zeros(b, h, w + 1, device=p.device, dtype=torch.int32)
        hist.scatter_add_(2, _column_of(xc, w), torch.ones_like(xc, dtype=torch.int32))
        return (torch.cumsum(hist, 2)[..., :w] % 2) == 1


def render_polygon(polygon: torch.Tensor, size: tuple[int, int], tau: float = 1.0, band: float = 8.0) -> torch.Tensor:
    """Soft mask ``sigmoid(sd / tau)`` of (B, N, 2) closed polygons -> (B, H, W), differentiable.

    Args:
        polygon: (B, N, 2) vertex (x, y) pixel coordinates, in order (either orientation).
        size: (H, W) output size.
        tau: temperature in pixels.
        band: distances are computed (with gradient) within ``band * tau`` of the boundary; other
            pixels take their hard value.
    """
    _check(polygon, size, tau)
    h, w = size
    b, n, _ = polygon.shape
    inside = rasterize_polygon(polygon, size)
    out = inside.to(polygon.dtype).reshape(-1)
    flat = polygon.reshape(b * n, 2)
    ia = torch.arange(b * n, device=polygon.device)
    ib = (ia // n) * n + (ia + 1) % n
    ax, ay, bx, by = _edges(flat, ia, ib)
    with torch.no_grad():
        e, py, px = _band_pairs(ax.detach(), ay.detach(), bx.detach(), by.detach(), size, band * tau)
    if e.numel() == 0:
        return out.reshape(b, h, w)
    d2 = _segment_d2(px.to(flat.dtype), py.to(flat.dtype), ax[e], ay[e], bx[e], by[e])
    key = (e // n) * (h * w) + py * w + px
    pixels, inverse = torch.unique(key, return_inverse=True)
    dmin2 = d2.new_full((pixels.numel(),), math.inf).scatter_reduce(0, inverse, d2, "amin", include_self=False)
    sign = torch.where(inside.reshape(-1)[pixels], 1.0, -1.0).to(d2.dtype)
    values = torch.sigmoid(sign * torch.sqrt(dmin2 + _EPS) / tau)
    return out.index_put((pixels,), values).reshape(b, h, w)


def render_polygon_naive(polygon: torch.Tensor, size: tuple[int, int], tau: float = 1.0) -> torch.Tensor:
    """Reference: distance of every pixel to every edge with full autograd, (B, N, 2) -> (B, H, W)."""
    _check(polygon, size, tau)
    h, w = size
    ys, xs = torch.meshgrid(torch.arange(h, dtype=polygon.dtype, device=polygon.device),
                            torch.arange(w, dtype=polygon.dtype, device=polygon.device), indexing="ij")
    px, py = xs.reshape(1, -1, 1), ys.reshape(1, -1, 1)
    a, q = polygon[:, None], polygon.roll(-1, dims=1)[:, None]
    d2 = _segment_d2(px, py, a[..., 0], a[..., 1], q[..., 0], q[..., 1]).amin(dim=2)
    sign = torch.where(rasterize_polygon(polygon, size).reshape(polygon.shape[0], -1), 1.0, -1.0).to(d2.dtype)
    return torch.sigmoid(sign * torch.sqrt(d2 + _EPS) / tau).reshape(-1, h, w)


# ------------------------------------------------------------------------------------------------
# triangle mode (the paper's route)
# ------------------------------------------------------------------------------------------------
def _inside_np(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd inside test of (M, 2) points in a (N, 2) polygon (numpy, same rule as the renderer)."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    x, y = points[:, :1], points[:, 1:]
    crosses = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    dy = np.where(crosses, b[None, :, 1] - a[None, :, 1], 1.0)
    xc = a[None, :, 0] + (y - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / dy
    return (np.sum(crosses & (x > xc), axis=1) % 2) == 1


def triangulate(polygon: torch.Tensor) -> list[torch.Tensor]:
    """Delaunay triangulation of each polygon's vertices plus triangle selection.

    Args:
        polygon: (B, N, 2) region polygons (polyline + auxiliary points).

    Returns:
        per batch item a (F, 3) int64 tensor of vertex indices of the triangles whose centroid lies
        inside the polygon (detached: the triangulation is recomputed every step, not differentiated).
    """
    faces = []
    for poly in polygon.detach().cpu().double().numpy():
        tri = Delaunay(poly, qhull_options="QJ Qbb")
        simplices = tri.simplices
        keep = _inside_np(poly[simplices].mean(axis=1), poly)
        faces.append(torch.as_tensor(simplices[keep], dtype=torch.int64, device=polygon.device))
    return faces


def render_triangles(vertices: torch.Tensor, faces: list[torch.Tensor], size: tuple[int, int], tau: float = 1.0,
                     band: float = 8.0, hard: bool = False) -> torch.Tensor:
    """Probabilistic union ``1 - prod_t (1 - sigmoid(sd_t / tau))`` of soft triangles -> (B, H, W).

    Args:
        vertices: (B, N, 2) vertex pixel coordinates.
        faces: per batch item (F_b, 3) int64 vertex indices (see :func:`triangulate`).
        size: (H, W).
        tau: temperature in pixels; band: as in :func:`render_polygon`.
        hard: return the hard union of the triangles (no gradient).
    """
    _check(vertices, size, tau)
    h, w = size
    b, n, _ = vertices.shape
    dev = vertices.device
    flat = vertices.reshape(b * n, 2)
    face = torch.cat([f + i * n for i, f in enumerate(faces)]) if faces else torch.zeros(0, 3, dtype=torch.long)
    face = face.to(dev)
    face_batch = torch.cat([torch.full((len(f),), i, dtype=torch.long, device=dev) for i, f in enumerate(faces)])
    n_faces = face.shape[0]
    ax, ay, bx, by = _edges(flat, face.reshape(-1), face.roll(-1, dims=1).reshape(-1))  # 3 edges per face
    with torch.no_grad():  # number of triangles covering each pixel centre, by scan line
        rows = torch.arange(h, device=dev, dtype=flat.dtype).view(1, h)
        xc = _crossing_x(*(v.detach().view(-1, 1) for v in (ax, ay, bx, by)), rows, math.inf)
        xc = xc.view(n_faces, 3, h).sort(dim=1).values  # a triangle meets a row 0 or 2 times
        hist = torch.zeros(b, h, w + 1, device=dev, dtype=torch.int32)
        index = (face_batch.view(-1, 1) * h + torch.arange(h, device=dev).view(1, h)) * (w + 1)
        for k, step in ((0, 1), (1, -1)):
            col = _column_of(torch.nan_to_num(xc[:, k], posinf=float(w)), w)
            hist.view(-1).scatter_add_(0, (index + col).view(-1), torch.full((n_faces * h,), step, device=dev,
                                                                               dtype=torch.int32))
        count = torch.cumsum(hist, 2)[..., :w].reshape(-1)
    out = (count > 0).to(vertices.dtype)
    if hard or n_faces == 0:
        return out.reshape(b, h, w)
    with torch.no_grad():
        e, py, px = _band_pairs(ax.detach(), ay.detach(), bx.detach(), by.detach(), size, band * tau)
    if e.numel() == 0:
        return out.reshape(b, h, w)
    fx, fy = px.to(flat.dtype), py.to(flat.dtype)
    d2 = _segment_d2(fx, fy, ax[e], ay[e], bx[e], by[e])
    tri = e // 3
    pair_key = tri * (h * w) + py * w + px
    pairs, inverse = torch.unique(pair_key, return_inverse=True)
    dmin2 = d2.new_full((pairs.numel(),), math.inf).scatter_reduce(0, inverse, d2, "amin", include_self=False)
    with torch.no_grad():  # is the pixel of each (triangle, pixel) pair inside that triangle?
        p_tri, p_pix = pairs // (h * w), pairs % (h * w)
        p_x, p_y = (p_pix % w).to(flat.dtype), (p_pix // w).to(flat.dtype)
        edge3 = p_tri.view(-1, 1) * 3 + torch.arange(3, device=dev).view(1, 3)
        xe = _crossing_x(ax[edge3].detach(), ay[edge3].detach(), bx[edge3].detach(), by[edge3].detach(),
                         p_y.view(-1, 1), math.inf)
        inside = ((xe < p_x.view(-1, 1)).sum(dim=1) % 2) == 1
        pixel_key = face_batch[p_tri] * (h * w) + p_pix
        pixels, pix_inverse = torch.unique(pixel_key, return_inverse=True)
        inside_in_band = torch.zeros(pixels.numel(), dtype=torch.int64, device=dev).index_add_(
            0, pix_inverse, inside.long())
        deep = (count[pixels] - inside_in_band) > 0  # inside another triangle, beyond its band
    sd = torch.where(inside, 1.0, -1.0).to(d2.dtype) * torch.sqrt(dmin2 + _EPS)
    total = d2.new_zeros(pixels.numel()).index_add(0, pix_inverse, F.softplus(sd / tau))
    values = torch.where(deep, torch.ones_like(total), -torch.expm1(-total))
    return out.index_put((pixels,), values).reshape(b, h, w)


# ------------------------------------------------------------------------------------------------
# the region renderer used by Net-II
# ------------------------------------------------------------------------------------------------
def render_region(polyline: torch.Tensor, size: tuple[int, int], *, mode: Mode = "polygon", tau: float = 1.0,
                  band: float = 8.0, n_aux: int = 3, margin: float = 0.0, hard: bool = False) -> torch.Tensor:
    """Render the region below an open polyline, closed by auxiliary bottom-border points.

    Args:
        polyline: (B, T, 2) vertex (x, y) pixel coordinates, left to right.
        size: (H, W) output size in pixels.
        mode: ``"polygon"`` or ``"triangles"`` (see the module docstring).
        tau: temperature in pixels; band: see :func:`render_polygon`.
        n_aux: auxiliary points on the bottom border (>= 2); margin: their distance outside the image.
        hard: hard 0/1 mask (inference), no gradient.

    Returns:
        (B, H, W) mask in [0, 1] (dtype of ``polyline``).
    """
    aux = auxiliary_points(size, n_aux, margin, dtype=polyline.dtype, device=polyline.device)
    polygon = close_region(polyline, aux)
    if mode == "polygon":
        if hard:
            _check(polygon, size, tau)
            return rasterize_polygon(polygon, size).to(polyline.dtype)
        return render_polygon(polygon, size, tau, band)
    if mode == "triangles":
        _check(polygon, size, tau)
        return render_triangles(polygon, triangulate(polygon), size, tau, band, hard)
    raise ValueError(f"renderer mode must be 'polygon' or 'triangles', got {mode!r}")
