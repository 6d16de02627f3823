"""Receding-horizon run over the synthetic route: flat and ray-cast rendering, collision checks, no collision,
the predict step, GIF + CSV."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from PIL import Image

import psvnet.planner.route as route_module
from psvdata.geometry import sne_normals
from psvnet.planner import PlannerConfig, RouteConfig, make_planner, run_route
from psvnet.planner.files import ROUTE_CSV, ROUTE_GIF, ROUTE_JSON, write_route
from psvnet.planner.route import CSV_COLUMNS, footprint, make_world, render, sweep
from psvnet.planner.scene import Rays, render_view

SHORT = RouteConfig(image_size=(94, 310), straight_m=12.0, bend_deg=20.0, bend_length_m=16.0, n_obstacles=2,
                    max_steps=30, seed=3)


def test_render_projects_the_world_into_the_camera() -> None:
    planner = make_planner(PlannerConfig(), SHORT.image_size)
    world = make_world(SHORT)
    h, w = SHORT.image_size
    pixels = np.stack(np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float)), -1)
    ground, on_ground = planner.camera.backproject(pixels)
    mask, rgb = render(world, np.zeros(3), ground, on_ground)
    (u0, v0), (u1, v1) = np.rint(planner.camera.project(np.array([[0.0, 8.0], [6.0, 8.0]]))[0]).astype(int)
    assert mask[v0, u0] == 1 and mask[v1, u1] == 0  # road centre / 6 m to the right: off the 8 m road
    assert mask[0].sum() == 0 and tuple(rgb[0, 0]) == (150, 190, 235)  # sky
    ox, oz, radius = world.obstacles[0]
    assert world.lookup(np.array([ox, oz])) == 0 and world.lookup(np.array([ox + radius + 0.2, oz])) == 1


def rays_and_truth_K() -> tuple[Rays, np.ndarray]:
    """Rays of the planner camera at the SHORT size, and the config's intrinsics scaled as ``resized`` does."""
    config = PlannerConfig()
    sy, sx = SHORT.image_size[0] / config.image_size[0], SHORT.image_size[1] / config.image_size[1]
    K = np.array([[config.fx * sx, 0.0, (config.cx + 0.5) * sx - 0.5],
                  [0.0, config.fy * sy, (config.cy + 0.5) * sy - 0.5], [0.0, 0.0, 1.0]])
    return Rays.from_camera(make_planner(config, SHORT.image_size).camera), K


def test_ray_cast_depth_of_the_ground_and_an_obstacle() -> None:
    rays, K = rays_and_truth_K()
    np.testing.assert_allclose(rays.K, K, atol=1e-9)
    np.testing.assert_allclose(rays.origin, (0.0, -PlannerConfig().camera_height_m, 0.0), atol=1e-12)
    world = make_world(SHORT)
    view = render_view(world, np.zeros(3), rays)
    h = PlannerConfig().camera_height_m
    u, v = 150, 80  # road ahead, no obstacle: pitch 0, so Z = fy h / (v - cy)
    assert view.surface[v, u] == 0 and view.mask[v, u] == 1
    np.testing.assert_allclose(view.depth[v, u], K[1, 1] * h / (v - K[1, 2]), rtol=1e-6)
    assert (view.depth[view.surface < 0] == 0).all() and view.surface[0].max() == -1  # sky
    # drive up to the first obstacle: its pixels are nearer than the ground their rays would reach behind it
    ox, oz, radius = world.obstacles[0]
    view = render_view(world, np.array([ox + 1.0, oz - 8.0, 0.0]), rays)
    rows, cols = np.nonzero(view.surface == 1)
    assert rows.size > 50 and view.mask[rows, cols].sum() == 0
    depth = view.depth[rows, cols]
    below = rows > K[1, 2] + 1
    assert (depth[below] < K[1, 1] * h / (rows[below] - K[1, 2])).all()
    assert (depth > 8.0 - radius - 1e-6).all() and (depth < 8.0 + radius).all()  # Z-depth = forward distance
    assert len({tuple(c) for c in view.rgb[rows, cols]}) > 1  # shaded


def test_sne_normals_of_the_rendered_ground_point_up() -> None:
    rays, _ = rays_and_truth_K()
    view = render_view(make_world(RouteConfig(image_size=SHORT.image_size, n_obstacles=0)), np.zeros(3), rays)
    normals = sne_normals(view.depth, rays.K)
    inner = np.zeros(view.depth.shape, bool)
    inner[int(rays.K[1, 2]) + 4:-1, 1:-1] = True
    np.testing.assert_allclose(normals[:, inner].T, np.broadcast_to((0.0, -1.0, 0.0), (inner.sum(), 3)), atol=1e-3)


def test_sweep_detects_a_footprint_on_an_obstacle() -> None:
    world = make_world(SHORT)
    body = footprint(SHORT)
    ox, oz, _ = world.obstacles[0]
    hit, clearance = sweep(world, np.array([ox, oz - 6.0, 0.0]), 0.0, 6.0, body, 0.25)
    assert hit and clearance == 0.0
    hit, clearance = sweep(world, np.zeros(3), 0.0, 2.0, body, 0.25)
    assert not hit and clearance > 2.0


def test_receding_horizon_route_has_no_collision(tmp_path) -> None:
    planner = make_planner(PlannerConfig(), SHORT.image_size)
    result = run_route(planner, SHORT, keep_frames=True, progress=False)
    assert result.status == "reached" and result.collisions == 0
    assert not any(row["collision"] for row in result.rows) and result.min_clearance_m > 0.0
    assert len(result.frames) == len(result.rows) == len(result.trajectory) - 1
    # the planner had to dodge: it did not drive straight all the way
    assert len({row["index"] for row in result.rows}) > 1
    summary = write_route(tmp_path, PlannerConfig(), SHORT, result)
    table = pd.read_csv(tmp_path / ROUTE_CSV)
    assert list(table.columns) == list(CSV_COLUMNS) and len(table) == len(result.rows)
    assert (~table["collision"]).all() and (table["mask_source"] == "truth").all() and (table["mask_iou"] == 1).all()
    with Image.open(tmp_path / ROUTE_GIF) as gif:
        assert gif.n_frames == len(result.rows)
    assert (tmp_path / ROUTE_JSON).is_file() and summary["collisions"] == 0


def test_a_perfect_predictor_reproduces_the_truth_route(monkeypatch) -> None:
    planner = make_planner(PlannerConfig(), SHORT.image_size)
    truth = run_route(planner, SHORT, progress=False)
    seen = []

    def recording_render(*args):
        seen.append(render_view(*args))
        return seen[-1]

    monkeypatch.setattr(route_module, "render_view", recording_render)
    calls = []

    def perfect(rgb: np.ndarray, normals: np.ndarray) -> np.ndarray:
        calls.append((rgb.shape, rgb.dtype, normals.shape))
        return seen[-1].mask == 1

    result = run_route(planner, SHORT, predictor=perfect, progress=False)
    assert calls[0] == ((*SHORT.image_size, 3), np.uint8, (3, *SHORT.image_size)) and len(calls) == len(result.rows)
    np.testing.assert_array_equal(result.trajectory, truth.trajectory)
    assert (result.status, result.collisions, result.min_clearance_m) == (truth.status, truth.collisions,
                                                                        truth.min_clearance_m)
    skip = {"plan_ms", "predict_ms", "mask_source"}
    assert [{k: v for k, v in r.items() if k not in skip} for r in result.rows] == \
        [{k: v for k, v in r.items() if k not in skip} for r in truth.rows]
    assert {r["mask_source"] for r in result.rows} == {"predicted"} and result.summary()["mean_mask_iou"] == 1.0


def test_a_blind_predictor_collides_without_raising() -> None:
    config = RouteConfig(**{**SHORT.__dict__, "max_steps": 10, "obstacle_offset_m": (0.0, 0.0)})  # in the way
    result = run_route(make_planner(PlannerConfig(), SHORT.image_size), config,
                       predictor=lambda rgb, normals: np.ones(rgb.shape[:2], bool), progress=False)
    assert result.status == "max_steps" and len(result.rows) == 10
    assert result.collisions == sum(r["collision"] for r in result.rows) > 0 and result.min_clearance_m == 0.0
    assert all(0.0 < r["mask_iou"] < 1.0 for r in result.rows)
    summary = result.summary()
    assert summary["collisions"] == result.collisions and 0.0 < summary["mean_mask_iou"] < 1.0


def test_route_config_validates() -> None:
    with pytest.raises(ValueError, match="step_m"):
        RouteConfig(step_m=0.0)
    with pytest.raises(ValueError, match="image_size"):
        run_route(make_planner(PlannerConfig(), (125, 414)), SHORT, progress=False)
