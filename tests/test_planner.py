"""Planner core: camera projection, ground SEDF, primitives, costs, feasibility, memory, benchmark."""

from __future__ import annotations

import json

import numpy as np
import pytest

from psvdata.config import build_config
from psvdata.errors import ConfigError, DataError
from psvdata.io import read_png
from psvnet.planner import Goal, GroundCamera, PlannerConfig, bench_planner, make_planner
from psvnet.planner.files import read_calib
from psvnet.planner.plan import Planner
from psvnet.planner.primitives import advance, arc_points, to_vehicle, to_world
from psvnet.planner.sedf import UNKNOWN

K = np.array([[700.0, 0.0, 600.0], [0.0, 700.0, 180.0], [0.0, 0.0, 1.0]])
SIZE = (375, 1242)


def ground_mask(camera: GroundCamera, inside) -> np.ndarray:
    """(H, W) uint8 mask of the pixels whose ground point (x, z) satisfies ``inside(x, z)``."""
    h, w = camera.height, camera.width
    pixels = np.stack(np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float)), -1)
    xz, on_ground = camera.backproject(pixels)
    return (on_ground & inside(xz[..., 0], xz[..., 1])).astype(np.uint8)


@pytest.fixture(scope="module")
def planner() -> Planner:
    config = PlannerConfig(fx=700.0, fy=700.0, cx=600.0, cy=180.0, image_size=SIZE, camera_height_m=1.6)
    return make_planner(config, SIZE)


def test_projection_of_ground_points_to_known_pixels() -> None:
    camera = GroundCamera.from_height_pitch(K, 1.6, 0.0, SIZE)
    uv, front = camera.project(np.array([[0.0, 10.0], [2.0, 10.0], [-1.0, 5.0]]))
    np.testing.assert_allclose(uv, [[600.0, 180.0 + 700 * 0.16], [740.0, 292.0], [460.0, 180.0 + 700 * 1.6 / 5]])
    assert front.all()
    # pitched down: the optical axis meets the ground at z = h / tan(pitch), imaged at the principal point
    pitched = GroundCamera.from_height_pitch(K, 1.6, 0.1, SIZE)
    uv, _ = pitched.project(np.array([0.0, 1.6 / np.tan(0.1)]))
    np.testing.assert_allclose(uv, [600.0, 180.0], atol=1e-9)
    xz, on_ground = pitched.backproject(np.array([[600.0, 180.0], [10.0, 300.0], [600.0, 50.0]]))
    np.testing.assert_allclose(xz[0], [0.0, 1.6 / np.tan(0.1)], atol=1e-9)
    np.testing.assert_allclose(pitched.project(xz[1])[0], [10.0, 300.0], atol=1e-9)
    assert on_ground.tolist() == [True, True, False]  # row 50 is above the horizon


def test_resized_camera_scales_pixel_centres() -> None:
    camera = GroundCamera.from_height_pitch(K, 1.6, 0.0, SIZE)
    small = camera.resized((125, 414))
    uv, _ = camera.project(np.array([1.0, 12.0]))
    uv_small, _ = small.project(np.array([1.0, 12.0]))
    np.testing.assert_allclose(uv_small, (uv + 0.5) * np.array([414 / 1242, 125 / 375]) - 0.5)


def test_kitti_calib_places_camera_over_the_road(real_data) -> None:
    root = real_data / "kitti_road" / "training"
    calib = read_calib(root / "calib" / "um_000000.txt")
    camera = GroundCamera.from_calib(calib, SIZE)
    _, _, vt = np.linalg.svd(camera.P)
    centre = vt[-1, :3] / vt[-1, 3]  # camera centre in the ground frame
    assert abs(-centre[1] - 1.597) < 0.01 and abs(centre[0]) < 1e-9 and abs(centre[2]) < 1e-9
    gt = read_png(root / "gt_image_2" / "um_road_000000.png")
    road = (gt[..., 2] > 0) & (gt[..., 1] == 0) & (gt[..., 0] > 0)
    uv, _ = camera.project(np.stack([np.zeros(7), np.linspace(8.0, 20.0, 7)], -1))
    cols, rows = np.rint(uv).astype(int).T
    assert road[rows, cols].all(), "points straight ahead must land on the annotated road"
    far, _ = camera.project(np.array([0.0, 1e4]))
    assert abs(far[1] - 172.85) < 8  # the horizon of a level camera lies near cy


def test_calib_without_height_or_road_transform_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(DataError, match="camera_height_m"):
        GroundCamera.from_calib({"K": K}, SIZE, source="x.json")
    bad = tmp_path / "calib.txt"
    bad.write_text("P2: 1 2 3\n")
    with pytest.raises(DataError, match="calib.txt"):
        read_calib(bad)


def test_arcs_and_poses_are_consistent() -> None:
    points = arc_points(np.array([0.0, 0.1, -0.1]), np.array([np.pi / 0.2]))  # a quarter turn at k = 0.1
    np.testing.assert_allclose(points[0, 0], [0.0, np.pi / 0.2])
    np.testing.assert_allclose(points[1, 0], [10.0, 10.0], atol=1e-9)  # right turn of radius 10
    np.testing.assert_allclose(points[2, 0], [-10.0, 10.0], atol=1e-9)
    pose = np.array([3.0, -2.0, 0.4])
    end = advance(pose, 0.1, np.pi / 0.2)
    np.testing.assert_allclose(to_vehicle(pose, end[:2]), [10.0, 10.0], atol=1e-9)
    np.testing.assert_allclose(end[2], 0.4 + np.pi / 2)
    np.testing.assert_allclose(to_vehicle(pose, to_world(pose, np.array([1.5, 2.5]))), [1.5, 2.5])


def test_ground_sedf_measures_metric_clearance(planner: Planner) -> None:
    mask = ground_mask(planner.camera, lambda x, z: np.abs(x) < 2.0)
    distance = planner.ground.distance_m(planner.ground.bev_mask(mask))
    grid = planner.ground.grid
    for z in (7.0, 10.0, 14.0):
        row, col, inside = grid.cell(np.array([0.0, z]))
        assert inside and abs(distance[row, col] - 2.0) < 0.15
        row, col, _ = grid.cell(np.array([1.0, z]))
        assert abs(distance[row, col] - 1.0) < 0.15
    field = planner.sedf(mask)
    uv, _ = planner.camera.project(np.array([[0.0, 10.0], [1.0, 10.0], [3.0, 10.0]]))
    cols, rows = np.rint(uv).astype(int).T
    np.testing.assert_allclose(field[rows, cols], [1.0, 0.5, 0.0], atol=0.08)  # r = 2 m
    assert np.isnan(field[0, 0])  # sky: outside the planning area


def test_straight_corridor_prefers_the_straight_primitive(planner: Planner) -> None:
    mask = ground_mask(planner.camera, lambda x, z: np.abs(x) < 3.0)
    result = planner.plan(mask, Goal(heading_deg=0.0))
    assert result.feasible and result.index == len(result.curvature) // 2 and result.chosen_curvature == 0.0
    assert result.collision_cost[result.index] < result.collision_cost[result.feasible_mask].max()


def test_obstacle_on_the_left_moves_the_choice_right(planner: Planner) -> None:
    free = ground_mask(planner.camera, lambda x, z: np.abs(x) < 4.5)
    blocked = ground_mask(planner.camera, lambda x, z: (np.abs(x) < 4.5) & (np.hypot(x + 0.8, z - 12.0) > 1.0))
    straight = planner.plan(free, Goal(heading_deg=0.0))
    dodge = planner.plan(blocked, Goal(heading_deg=0.0))
    assert straight.chosen_curvature == 0.0
    assert dodge.feasible and dodge.chosen_curvature > 0.0
    middle = len(dodge.curvature) // 2
    assert not dodge.feasible_mask[middle] or dodge.cost[middle] > dodge.cost[dodge.index]


def test_goal_decides_when_clearance_is_equal(planner: Planner) -> None:
    mask = np.ones(SIZE, np.uint8)
    right = planner.plan(mask, Goal(heading_deg=20.0))
    assert np.allclose(right.collision_cost[right.feasible_mask], 0.0)  # every feasible arc has full clearance
    assert right.chosen_curvature > 0.0
    assert planner.plan(mask, Goal(heading_deg=-20.0)).chosen_curvature == -right.chosen_curvature
    assert planner.plan(mask, Goal(point=(6.0, 14.0))).chosen_curvature > 0.0
    assert planner.plan(mask, Goal(heading_deg=0.0)).chosen_curvature == 0.0


def test_everything_infeasible_is_a_result_not_an_exception(planner: Planner) -> None:
    result = planner.plan(np.zeros(SIZE, np.uint8), Goal(heading_deg=0.0))
    assert not result.feasible and result.index is None and result.chosen_curvature is None
    assert result.reason.startswith("no feasible primitive")
    assert np.isinf(result.cost).all()
    record = json.loads(json.dumps(result.to_dict()))
    assert record["feasible"] is False and record["primitives"]["cost"] == [None] * len(result.curvature)


def test_arcs_leaving_the_image_are_infeasible() -> None:
    config = PlannerConfig(max_curvature=0.3, n_primitives=7)
    planner = make_planner(config, (125, 414))
    result = planner.plan(np.ones((125, 414), np.uint8), Goal(heading_deg=0.0))
    assert result.counts["leaves_image"] >= 2
    assert not result.feasible_mask[0] and not result.feasible_mask[-1] and result.feasible_mask[3]


def test_memory_checks_the_blind_zone(planner: Planner) -> None:
    mask = np.ones(SIZE, np.uint8)
    grid = planner.ground.grid
    memory = np.full((grid.rows, grid.cols), UNKNOWN, np.uint8)
    row, col, _ = grid.cell(np.array([0.0, 3.0]))  # 3 m ahead: below the image
    memory[row - 3: row + 4, col - 3: col + 4] = 0
    without = planner.plan(mask, Goal(heading_deg=0.0))
    with_memory = planner.plan(mask, Goal(heading_deg=0.0), memory)
    middle = len(without.curvature) // 2
    assert without.feasible_mask[middle] and not with_memory.feasible_mask[middle]
    # carrying the memory 2 m forward moves the obstacle to 1 m ahead
    moved = planner.ground.carry(memory, 0.0, 2.0)
    r1, c1, _ = grid.cell(np.array([0.0, 1.0]))
    assert moved[r1, c1] == 0 and moved[row, col] == UNKNOWN


def test_goal_parsing_and_config_validation() -> None:
    assert Goal.parse("15") == Goal(heading_deg=15.0)
    assert Goal.parse("3.5, 20") == Goal(point=(3.5, 20.0))
    for bad in ("left", "1,2,3", "0,0"):
        with pytest.raises(ValueError):
            Goal.parse(bad)
    with pytest.raises(ConfigError, match="unknown keys"):
        build_config(PlannerConfig, {"n_primitive": 21}, where="planner")
    with pytest.raises(ConfigError, match="min_clearance_m"):
        PlannerConfig(min_clearance_m=3.0, clearance_radius_m=2.0)


def test_mask_of_the_wrong_size_names_both_shapes(planner: Planner) -> None:
    with pytest.raises(ValueError, match=r"\(375, 1242\).*\(10, 10\)"):
        planner.plan(np.ones((10, 10), np.uint8), Goal(heading_deg=0.0))


def test_bench_planner_reports_timings() -> None:
    result = bench_planner(repeats=3, size=(125, 414))
    assert result["n_primitives"] == 21 and result["size"] == [125, 414] and result["repeats"] == 3
    assert 0 < result["min_ms"] <= result["median_ms"] <= result["p90_ms"] and result["n_feasible"] > 0
