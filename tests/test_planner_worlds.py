"""Route worlds free space is visible in (outdoor curbs, indoor corridor): geometry, the closed loop on exact
masks and on a predictor returning the true free space, a prior-only predictor that collides on a bend (the
test can fail), multi-seed outputs, the unlabelled training frames in the INDOOR layout, and the options
``psvnet plan --route`` refuses."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner

import psvnet.planner.route as route_module
from psvdata.geometry import sne_normals
from psvdata.readers.indoor import read_indoor_camera
from psvdata.synth.shading import mat
from psvnet.cli import main
from psvnet.planner import make_planner, run_route
from psvnet.planner.route import make_world, view_of
from psvnet.planner.run import drive_routes, route_configs, write_route_frames
from psvnet.planner.scene import Rays

# Small copies of the demo worlds (params.yaml planner.route.{outdoor,indoor}): short routes, small images.
INDOOR = {"route": {"indoor": {
    "planner": {"max_curvature": 0.6, "arc_length_m": 2.5, "n_samples": 24, "clearance_radius_m": 0.6,
                "min_clearance_m": 0.35, "bev_resolution_m": 0.04, "fx": 525.0, "fy": 525.0, "cx": 319.5,
                "cy": 239.5, "image_size": [480, 640], "camera_height_m": 0.8, "camera_pitch_rad": 0.26},
    "image_size": [48, 64], "resolution_m": 0.02, "road_width_m": 2.4, "straight_m": 2.0, "bend_deg": 45.0,
    "bend_length_m": 3.0, "second_bend_deg": -45.0, "n_obstacles": 2, "obstacle_radius_m": [0.2, 0.25],
    "obstacle_height_m": [1.6, 1.85], "obstacle_offset_m": [0.35, 0.55], "n_parked": 1,
    "parked_size_m": [0.5, 1.0, 0.9], "wall_height_m": [2.5, 2.7], "feature_every_m": 3.0, "step_m": 0.4,
    "lookahead_m": 2.5, "goal_radius_m": 0.8, "max_steps": 40, "vehicle_width_m": 0.5, "vehicle_length_m": 0.6,
    "front_overhang_m": 0.3, "check_every_m": 0.05, "seeds": [0, 1], "train_seeds": [100]}}}
OUTDOOR = {"route": {"outdoor": {
    "planner": {"arc_length_m": 12.0, "n_samples": 24}, "image_size": [64, 208], "road_width_m": 8.0,
    "straight_m": 8.0, "bend_deg": 30.0, "bend_length_m": 12.0, "n_obstacles": 1, "obstacle_radius_m": [0.3, 0.5],
    "obstacle_height_m": [1.9, 2.5], "obstacle_offset_m": [1.0, 1.5], "n_parked": 1, "feature_every_m": 0.35,
    "max_steps": 30, "seeds": [0], "train_seeds": [100], "depth_scale": 256.0}}}


def configs(section: dict, world: str):
    return route_configs(section, world)


def test_outdoor_curbs_and_walls_are_visible_to_the_sne_normals() -> None:
    planner_config, config = configs(OUTDOOR, "outdoor")
    config = dataclasses.replace(config, image_size=(96, 312))
    world = make_world(config)
    assert world.kind == "outdoor" and world.scene is not None
    rays = Rays.from_camera(make_planner(planner_config, config.image_size).camera)
    view = view_of(world, np.zeros(3), rays, 0, 0)
    normals = sne_normals(view.depth, rays.K)
    rows = np.arange(60, 90)
    road_cols, edge = [], []
    for v in rows:  # along each image row: the road, then the curb at its edge (a face, not the ground)
        free = np.flatnonzero(view.mask[v])
        assert free.size > 10
        road_cols.append(free)
        edge.append(free[-1] + 1)
    up = -normals[1]
    inner = np.concatenate([up[v, c[3:-3]] for v, c in zip(rows, road_cols, strict=True)])
    assert np.median(inner) > 0.99  # the road is ground
    # just outside the free space, within two pixels: a curb face (normal far from vertical) in most rows
    faces = [min(up[v, e:e + 2]) < 0.8 for v, e in zip(rows, edge, strict=True)]
    assert np.mean(faces) > 0.6
    assert (view.mask == 0)[:, :5].all() or (view.mask[:, :5] == 0).mean() > 0.9  # the left verge is not free
    horizon = int(rays.K[1, 2])  # walls taller than the camera close the sides at the horizon (nothing beyond)
    assert (view.depth[horizon, :10] > 0).all() and (view.depth[horizon, -10:] > 0).all()


def test_outdoor_verges_are_bumpy_and_posts_hide_the_ground_behind_them() -> None:
    """What lets the normals see the outdoor free space (worlds.py decision): the verge beyond the curb is
    shrubs, not flat, and a post taller than the camera leaves no free pixel above its base in its columns."""
    from psvnet.normal_cues import OBSTACLE_ANGLE_DEG

    planner_config, config = configs(OUTDOOR, "outdoor")
    config = dataclasses.replace(config, image_size=(96, 312))
    world = make_world(config)
    assert world.heights.min() > planner_config.camera_height_m
    rays = Rays.from_camera(make_planner(planner_config, config.image_size).camera)
    view = view_of(world, np.zeros(3), rays, 0, 0)
    up = -sne_normals(view.depth, rays.K)[1]
    flat = up > np.cos(np.radians(OBSTACLE_ANGLE_DEG))
    verge = np.isin(view.material, [mat("sidewalk"), mat("grass"), mat("bush")])  # all beyond the curb but walls
    # most of what is seen beyond the curb is no ground (0.25 here; the flat paving of the first world: 0.48)
    assert verge.sum() > 500 and flat[verge].mean() < 0.35
    pole = view.material == mat("pole")
    assert pole.sum() > 20
    for c in np.flatnonzero(pole.any(0)):
        base = np.flatnonzero(pole[:, c]).max()
        assert not view.mask[:base, c].any()  # nothing free above the post's base: a notch, not a hole


def test_indoor_world_truth_is_the_corridor_floor() -> None:
    planner_config, config = configs(INDOOR, "indoor")
    world = make_world(config)
    rays = Rays.from_camera(make_planner(planner_config, config.image_size).camera)
    view = view_of(world, np.zeros(3), rays, 0, 0)
    assert 0.2 < view.mask.mean() < 0.8 and view.mask[-1, view.mask.shape[1] // 2] == 1
    assert (view.depth > 0).all()  # walls and ceiling: every ray hits something
    np.testing.assert_allclose(rays.K[0, 0], 525.0 * 64 / 640, rtol=1e-9)  # the INDOOR camera, resized


@pytest.mark.parametrize("section,world", [(INDOOR, "indoor"), (OUTDOOR, "outdoor")])
def test_exact_and_true_free_space_loops_reach_the_goal(section, world, monkeypatch) -> None:
    planner_config, config = configs(section, world)
    planner = make_planner(planner_config, config.image_size)
    config = dataclasses.replace(config, seed=config.seeds[0])
    exact = run_route(planner, config, progress=False)
    assert exact.status == "reached" and exact.collisions == 0
    seen = []

    def recording(*args):
        seen.append(view_of(*args))
        return seen[-1]

    monkeypatch.setattr(route_module, "view_of", recording)
    result = run_route(planner, config, predictor=lambda rgb, normals: seen[-1].mask == 1, progress=False)
    assert result.status == "reached" and result.collisions == 0
    assert result.summary()["mean_mask_iou"] == 1.0 and result.summary()["median_predict_ms"] is not None


def test_a_prior_only_predictor_collides_on_the_bend() -> None:
    """Negative control: a predictor that returns the prior whatever the scene (here the label prior of the
    straight start: its exact free space) cannot see the walls of the bends and drives into one."""
    planner_config, config = configs(INDOOR, "indoor")
    planner = make_planner(planner_config, config.image_size)
    config = dataclasses.replace(config, seed=0, max_steps=26)
    rays = Rays.from_camera(planner.camera)
    prior = view_of(make_world(config), np.zeros(3), rays, 0, 0).mask == 1

    result = run_route(planner, config, predictor=lambda rgb, normals: prior, progress=False)
    assert result.collisions > 0 and result.status != "reached"
    bend_start = next(i for i, r in enumerate(result.rows) if r["z_m"] >= config.straight_m - 0.5)
    assert not any(r["collision"] for r in result.rows[:bend_start])  # fine on the straight, lost at the bend


def test_multi_seed_run_writes_one_folder_per_seed(tmp_path) -> None:
    planner_config, config = configs(INDOOR, "indoor")
    config = dataclasses.replace(config, max_steps=3)
    runs = drive_routes(planner_config, config, tmp_path, progress=False)
    assert [r.seed for r in runs] == [0, 1]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["world"] == "indoor" and summary["seeds"] == [0, 1] and len(summary["runs"]) == 2
    for seed in (0, 1):
        record = json.loads((tmp_path / f"seed_{seed}" / "route.json").read_text())
        assert record["world"] == "indoor" and record["frames"] == 3 and record["status"] == "max_steps"
        assert (tmp_path / f"seed_{seed}" / "route.gif").stat().st_size > 0


def test_training_frames_are_an_indoor_tree_of_other_seeds(tmp_path) -> None:
    planner_config, config = configs(INDOOR, "indoor")
    config = dataclasses.replace(config, max_steps=3)
    n = write_route_frames(planner_config, config, tmp_path, progress=False)
    sequence = tmp_path / "indoor_seed100"
    assert n == 4 and len(list((sequence / "rgb").glob("*.png"))) == 4  # the start and 3 driven poses
    camera = read_indoor_camera(sequence / "camera.json", (48, 64, 3))
    assert camera.camera_height_m == 0.8 and camera.depth_scale == 1000.0 and camera.fx == pytest.approx(52.5)
    from psvdata.io import read_png_u16

    depth = read_png_u16(sequence / "depth" / "000000.png")
    assert depth.shape == (48, 64) and 500 < np.median(depth) < 8000  # millimetres, a corridor's depths
    with pytest.raises(Exception, match="test route"):
        write_route_frames(planner_config, config, tmp_path / "again", seeds=(0,), progress=False)


@pytest.mark.parametrize("option", [["--goal", "10"], ["--input", "x"], ["--frame", "f"], ["--image", "a.png"],
                                    ["--calib", "c.json"], ["--calib-size", "1,2"], ["--split", "train"]])
def test_route_refuses_options_it_does_not_use(option, tmp_path) -> None:
    result = CliRunner().invoke(main, ["plan", "--route", *option, "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and result.exception is None or isinstance(result.exception, SystemExit)
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and option[0] in lines[0] and "--route does not use" in lines[0]
    assert "Traceback" not in result.output and not (tmp_path / "o").exists()


def test_route_only_options_need_route(tmp_path) -> None:
    result = CliRunner().invoke(main, ["plan", "--mask", "m.png", "--world", "indoor", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "--world only works with --route" in result.output


def test_ground_material_of_the_truth() -> None:
    _, config = configs(OUTDOOR, "outdoor")
    world = make_world(config)
    ground = world.scene.objects[0]
    assert ground.kind == "bands" and ground.params["materials"][0] == mat("road")


def test_report_lists_route_runs_and_shows_a_failed_route_as_failed(tmp_path) -> None:
    from psvnet.report.routes import route_runs, route_section

    planner_config, config = configs(INDOOR, "indoor")
    drive_routes(planner_config, dataclasses.replace(config, max_steps=2), tmp_path / "indoor" / "exact",
                 progress=False)
    runs = route_runs(tmp_path)
    assert [(r["world"], r["source"], r["missing"]) for r in runs][:3] == [("outdoor", "predicted", True),
                                                                          ("outdoor", "predicted_ours", True),
                                                                          ("outdoor", "exact", True)]
    text = "\n".join(route_section(runs))
    assert "| indoor | exact | 0 | **failed** (max_steps) | 0 |" in text
    assert "| outdoor | predicted | - | missing" in text
    assert "0 of 2 routes reached the goal without collision." in text
    assert route_section(route_runs(tmp_path / "nothing")) == []


def test_route_test_seeds_were_never_driven_while_choosing_and_never_trained_on() -> None:
    """The route worlds' test routes (``seeds``) are neither training routes nor a route driven by the committed
    search that chose the settings (``reports/planner_route_seeds/W/search``, ``train_seed_*``): the
    configuration was chosen on routes 0-2, so the reported routes are 3-5 (issue 30, one selection rule)."""
    from pathlib import Path

    import yaml

    root = Path(__file__).resolve().parents[1]
    for profile in ("params.yaml", "params-paper.yaml"):
        route = yaml.safe_load((root / profile).read_text())["planner"]["route"]
        for world in ("outdoor", "indoor"):
            test = set(route[world]["seeds"])
            driven = {s for f in (root / "reports" / "planner_route_seeds" / world).rglob("summary.json")
                      if "heldout" not in str(f) for s in json.loads(f.read_text())["seeds"]}
            assert test and not test & set(route[world]["train_seeds"]), (profile, world)
            assert not test & driven, (profile, world, sorted(test & driven))
    assert {0, 1, 2} <= {s for f in (root / "reports" / "planner_route_seeds" / "outdoor" / "search").glob(
        "*/summary.json") for s in json.loads(f.read_text())["seeds"]}  # the search is there to be checked
