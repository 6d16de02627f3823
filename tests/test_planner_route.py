"""Receding-horizon run over the synthetic route: rendering, collision checks, no collision, GIF + CSV."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from psvnet.planner import PlannerConfig, RouteConfig, make_planner, run_route
from psvnet.planner.files import ROUTE_CSV, ROUTE_GIF, ROUTE_JSON, write_route
from psvnet.planner.route import CSV_COLUMNS, footprint, make_world, render, sweep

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
    assert (~table["collision"]).all()
    with Image.open(tmp_path / ROUTE_GIF) as gif:
        assert gif.n_frames == len(result.rows)
    assert (tmp_path / ROUTE_JSON).is_file() and summary["collisions"] == 0


def test_route_config_validates() -> None:
    with pytest.raises(ValueError, match="step_m"):
        RouteConfig(step_m=0.0)
    with pytest.raises(ValueError, match="image_size"):
        run_route(make_planner(PlannerConfig(), (125, 414)), SHORT, progress=False)
