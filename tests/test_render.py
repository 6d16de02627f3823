"""The differentiable renderer: gradients, gradcheck, areas, agreement with the naive version, fitting."""

from __future__ import annotations

import pytest
import torch

from psvnet.render import (
    auxiliary_points,
    close_region,
    rasterize_polygon,
    render_polygon,
    render_polygon_naive,
    render_region,
    render_triangles,
    triangulate,
)

MODES = ("polygon", "triangles")


def _polyline(size: tuple[int, int], n: int, seed: int = 0) -> torch.Tensor:
    h, w = size
    g = torch.Generator().manual_seed(seed)
    xs = torch.linspace(-0.5, w - 0.5, n)
    ys = h * 0.45 + h * 0.1 * torch.randn(n, generator=g, dtype=torch.float64).float()
    return torch.stack([xs, ys], 1)[None]


def _iou(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a & b).sum()) / float((a | b).sum())


@pytest.mark.parametrize("mode", MODES)
def test_gradients_finite_for_every_vertex(mode: str) -> None:
    size = (40, 120)
    verts = torch.cat([_polyline(size, 10, 1), _polyline(size, 10, 2)]).requires_grad_()
    mask = render_region(verts, size, mode=mode, tau=1.0)
    assert mask.shape == (2, 40, 120) and 0 <= mask.min() and mask.max() <= 1
    weights = torch.rand(mask.shape, generator=torch.Generator().manual_seed(0))
    (mask * weights).sum().backward()
    assert torch.isfinite(verts.grad).all()
    # every vertex moves the rendered boundary, so every vertex gets a gradient (the end vertices in y)
    assert (verts.grad[..., 1].abs() > 0).all()
    assert (verts.grad[:, 1:-1, 0].abs() > 0).all()


@pytest.mark.parametrize("mode", MODES)
def test_gradcheck_float64(mode: str) -> None:
    size = (10, 14)
    poly = torch.tensor([[[-0.5, 4.2], [4.1, 3.3], [8.7, 5.1], [13.5, 2.6]]], dtype=torch.float64,
                        requires_grad=True)

    def fn(v: torch.Tensor) -> torch.Tensor:
        polygon = close_region(v, auxiliary_points(size, 3, dtype=torch.float64))
        if mode == "polygon":
            return render_polygon(polygon, size, tau=1.5, band=50.0)
        return render_triangles(polygon, triangulate(polygon), size, tau=1.5, band=50.0)

    assert torch.autograd.gradcheck(fn, (poly,), eps=1e-6, atol=1e-5, rtol=1e-4)


def test_banded_matches_naive_forward_and_gradient() -> None:
    size = (48, 160)
    polygon = close_region(_polyline(size, 12, 3).double(), auxiliary_points(size, dtype=torch.float64))
    fast_in = polygon.clone().requires_grad_()
    naive_in = polygon.clone().requires_grad_()
    fast = render_polygon(fast_in, size, tau=1.0, band=8.0)
    naive = render_polygon_naive(naive_in, size, tau=1.0)
    assert (fast - naive).abs().max() < 4e-4  # sigmoid(-8) outside the band
    weights = torch.rand(fast.shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    (fast * weights).sum().backward()
    (naive * weights).sum().backward()
    scale = naive_in.grad.abs().max()
    assert (fast_in.grad - naive_in.grad).abs().max() < 0.02 * scale


@pytest.mark.parametrize("mode", MODES)
def test_area_of_a_triangle(mode: str) -> None:
    size = (60, 80)
    tri = torch.tensor([[[3.3, 4.7], [75.2, 12.1], [30.6, 55.4]]], dtype=torch.float64)
    (ax, ay), (bx, by), (cx, cy) = tri[0].tolist()
    area = 0.5 * abs((bx - ax) * (cy - ay) - (cx - ax) * (by - ay))
    if mode == "polygon":
        mask = render_polygon(tri, size, tau=0.5)
    else:
        mask = render_triangles(tri, [torch.tensor([[0, 1, 2]])], size, tau=0.5)
    assert abs(mask.sum().item() - area) < 0.01 * area
    hard = rasterize_polygon(tri, size).sum().item()
    assert abs(hard - area) < 0.02 * area


@pytest.mark.parametrize("mode", MODES)
def test_area_of_the_region_below_a_straight_line(mode: str) -> None:
    # a horizontal polyline at y = 19.5 closed along the bottom border: exactly 20 full rows of 50
    size = (40, 50)
    line = torch.stack([torch.linspace(-0.5, 49.5, 6), torch.full((6,), 19.5)], 1)[None].double()
    mask = render_region(line, size, mode=mode, tau=0.05)
    # triangle mode: interior edges through pixel centres leave seam pixels of 0.75 (the paper's route)
    assert mask.sum().item() == pytest.approx(20 * 50, abs=0.5 if mode == "polygon" else 6.0)
    assert (mask[0, 20:] > 0.7).all() and (mask[0, :20] < 1e-3).all()
    hard = render_region(line, size, mode=mode, hard=True)
    assert hard.sum().item() == 20 * 50 and hard[0, 20:].all() and not hard[0, :20].any()


@pytest.mark.parametrize(("mode", "tau", "move_x"), [("polygon", 1.0, True), ("polygon", 2.0, False),
                                                     ("triangles", 0.5, False)])
def test_fitting_recovers_a_target_region(mode: str, tau: float, move_x: bool) -> None:
    """Adam on the vertices (y only, or x and y) fits a target region to IoU >= 0.98.

    Measured (this setting, 150 steps): polygon 0.998 at tau 1 and 2; triangles 0.996 at tau 0.5 but
    0.978 at tau 1 and 0.92 at tau 2 (the interior seams bias the fit), and with x free the seams
    pull the triangle vertices sideways: one reason the polygon mode is the default.
    """
    size, n = (48, 96), 12
    target_line = torch.stack([torch.linspace(-0.5, 95.5, n),
                               torch.tensor([40, 34, 28, 22, 17, 14, 14, 17, 24, 31, 38, 44.0])], 1)[None]
    target = render_region(target_line, size, hard=True) > 0.5
    verts = torch.stack([torch.linspace(-0.5, 95.5, n), torch.full((n,), 30.0)], 1)[None].requires_grad_()
    opt = torch.optim.Adam([verts], lr=1.0)
    free = torch.ones(1, n, 2)
    free[:, [0, -1], 0] = 0  # the end vertices stay on the side borders
    if not move_x:
        free[..., 0] = 0
    start = render_region(verts.detach(), size, mode=mode, hard=True) > 0.5
    assert _iou(start, target) < 0.8
    for _ in range(150):
        mask = render_region(verts, size, mode=mode, tau=tau)
        loss = ((mask - target.double()) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        verts.grad *= free
        opt.step()
    fitted = render_region(verts.detach(), size, mode=mode, hard=True) > 0.5
    assert _iou(fitted, target) >= 0.98


def test_triangle_selection_drops_triangles_outside_the_region() -> None:
    # a V-shaped polyline: the convex hull includes the notch above the V, which must be dropped
    size = (30, 40)
    line = torch.tensor([[[-0.5, 2.0], [19.5, 25.0], [39.5, 2.0]]])
    polygon = close_region(line, auxiliary_points(size))
    faces = triangulate(polygon)[0]
    hard = render_triangles(polygon, [faces], size, hard=True)[0] > 0.5
    assert _iou(hard, rasterize_polygon(polygon, size)[0]) > 0.97
    assert not hard[5, 19]  # inside the notch, outside the region


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ValueError, match="bottom corners"):
        auxiliary_points((10, 10), 1)
    with pytest.raises(ValueError, match="tau"):
        render_polygon(torch.zeros(1, 4, 2), (8, 8), tau=0.0)
    with pytest.raises(ValueError, match="finite"):
        render_polygon(torch.full((1, 4, 2), float("nan")), (8, 8))
    with pytest.raises(ValueError, match="mode"):
        render_region(torch.zeros(1, 3, 2), (8, 8), mode="mesh")  # type: ignore[arg-type]
