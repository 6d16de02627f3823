"""The deployment scenario end to end on a tiny INDOOR route world: unlabelled frames of a training seed ->
``psvdata convert indoor`` -> the parametric prior -> PSV-Net trained a few steps at 0 % labels -> the closed loop
on its E2 predictions reaches the goal of a test route (a bend both ways, people and furniture in the way)
without collision; the same checkpoint's prior, returned whatever the scene, does not (negative control)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from psvdata.convert import convert, make_config
from psvdata.io import write_npy
from psvdata.prior import PriorConfig, parametric_prior
from psvnet.planner import make_planner, run_route
from psvnet.planner.files import route_predictor
from psvnet.planner.run import route_configs, write_route_frames
from psvnet.train import TrainConfig, train

# A short copy of the demo corridor (params.yaml planner.route.indoor) at 48x64; the network input is the
# frame size (no resize), so the test is about the loop, not the resampling.
SIZE = (48, 64)
INDOOR = {"route": {"indoor": {
    "planner": {"max_curvature": 0.6, "arc_length_m": 2.5, "n_samples": 24, "clearance_radius_m": 0.6,
                "min_clearance_m": 0.35, "bev_resolution_m": 0.04, "fx": 525.0, "fy": 525.0, "cx": 319.5,
                "cy": 239.5, "image_size": [480, 640], "camera_height_m": 0.8, "camera_pitch_rad": 0.26},
    "image_size": list(SIZE), "resolution_m": 0.02, "road_width_m": 2.4, "straight_m": 2.0, "bend_deg": 45.0,
    "bend_length_m": 3.0, "second_bend_deg": -45.0, "n_obstacles": 2, "obstacle_radius_m": [0.2, 0.25],
    "obstacle_height_m": [1.6, 1.85], "obstacle_offset_m": [0.35, 0.55], "n_parked": 1,
    "parked_size_m": [0.5, 1.0, 0.9], "wall_height_m": [2.5, 2.7], "feature_every_m": 3.0, "step_m": 0.4,
    "lookahead_m": 2.5, "goal_radius_m": 0.8, "max_steps": 40, "vehicle_width_m": 0.5, "vehicle_length_m": 0.6,
    "front_overhang_m": 0.3, "check_every_m": 0.05, "seeds": [0], "train_seeds": [100, 101],
    "frame_jitter_deg": 10.0}}}
# The Adam rates this fixture was built with (the earlier demo defaults): at the profile's KITTI-tuned paper-row
# rates (x 1/3 of the paper's) the few steps here leave Net-II at its start and the loop stops, as the evidence's
# route worlds show for that row (README, "Deployment"); this test is about the loop, so it keeps its rates.
TINY_PSV = {"vertices": 16, "net1_base": 4, "net1_levels": 2, "net2_base": 4, "gcn_hidden": 16, "gcn_blocks": 1,
            "sigma": 0.3, "lr1": 3e-3, "decoder_lr": 3e-2, "lr2": 5e-4}


@pytest.fixture(scope="module")
def deployed(tmp_path_factory) -> tuple[Path, object, object]:
    """(checkpoint, planner config, route config) of PSV-Net trained at 0 % labels on the training seeds."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("deploy")
    planner_config, config = route_configs(INDOOR, "indoor")
    write_route_frames(planner_config, config, root / "raw", progress=False)
    convert("indoor", root / "raw", root / "prepared", make_config("indoor", {}), progress=False)
    prior = root / "prior.npy"
    write_npy(prior, parametric_prior(SIZE, PriorConfig(parametric=True)))
    train(TrainConfig(prepared=str(root / "prepared"), out=str(root / "run"), dataset="indoor", prior=str(prior),
                      steps=120, batch_size=2, input_size=SIZE, labels=0.0, monitor_frames=0, bn_frames=0,
                      val_fraction=0.0, params=TINY_PSV))
    return root / "run" / "model.pt", planner_config, dataclasses.replace(config, seed=config.seeds[0])


def test_closed_loop_on_predictions_reaches_the_goal_without_collision(deployed) -> None:
    checkpoint, planner_config, config = deployed
    planner = make_planner(planner_config, config.image_size)
    predictor, source = route_predictor(checkpoint)
    result = run_route(planner, config, predictor=predictor, progress=False)
    summary = result.summary()
    assert source["input_size"] == list(SIZE)
    assert result.status == "reached", summary
    assert result.collisions == 0, summary
    assert summary["mean_mask_iou"] > 0.8, summary  # the loop followed the scene, not the prior
    assert np.degrees(abs(result.trajectory[:, 2]).max()) > 30  # it drove the bends


def test_the_checkpoint_prior_whatever_the_scene_fails_the_route(deployed) -> None:
    """Negative control with the same checkpoint: its prior (the parametric INDOOR shape), returned whatever the
    scene, leaves too little free space to plan an arc (the vehicle does not start), so the positive test above
    can fail. The collision of a scene-blind mask on a bend: tests/test_planner_worlds.py
    (test_a_prior_only_predictor_collides_on_the_bend)."""
    import cv2

    from psvnet.checkpoint import load_method

    checkpoint, planner_config, config = deployed
    planner = make_planner(planner_config, config.image_size)
    method, _ = load_method(checkpoint)
    prior = method.prior.detach().float().cpu().numpy()
    prior = cv2.resize(prior, (config.image_size[1], config.image_size[0]), interpolation=cv2.INTER_LINEAR) > 0.5
    result = run_route(planner, config, predictor=lambda rgb, normals: prior, progress=False)
    assert result.status != "reached", result.summary()
    assert result.summary()["mean_mask_iou"] < 0.6


def test_collision_events_count_consecutive_colliding_steps_once() -> None:
    """Driving over one obstacle touches it on consecutive steps (``collisions`` counts each step); the summary's
    ``collision_events`` counts each run once, and ``median_step_ms`` is prediction + planning."""
    from psvnet.planner.route import RouteResult, make_world

    _, config = route_configs(INDOOR, "indoor")
    hits = [False, True, True, True, False, False, True, True, False]
    rows = [{"collision": h, "plan_ms": 1.0, "predict_ms": 10.0, "mask_iou": 1.0, "mask_source": "predicted"}
            for h in hits]
    result = RouteResult("reached", rows, sum(hits), 0.0, [], make_world(config), np.zeros((len(hits) + 1, 3)))
    summary = result.summary()
    assert summary["collisions"] == 5 and summary["collision_events"] == 2 and summary["median_step_ms"] == 11.0


def test_surfaces_count_what_a_mask_calls_free_by_material() -> None:
    from psvdata.synth.shading import MATERIAL_ID
    from psvnet.planner.route import count_surfaces
    from psvnet.planner.scene import View

    road, sidewalk = MATERIAL_ID["road"], MATERIAL_ID["sidewalk"]
    material = np.array([[-1, -1, -1], [sidewalk, road, sidewalk], [sidewalk, road, road]], np.int16)
    truth = (material == road).astype(np.uint8)
    mask = np.array([[0, 0, 0], [1, 1, 0], [1, 1, 0]], np.uint8)  # both left sidewalk pixels, one road missed
    view = View(np.ones((3, 3), np.float32), np.zeros((3, 3), np.int16), truth, np.zeros((3, 3, 3), np.uint8),
                material)
    surfaces: dict[str, list[int]] = {}
    count_surfaces(surfaces, view, mask)
    count_surfaces(surfaces, view, truth)  # a perfect frame: adds pixels, no errors
    assert surfaces == {"sky": [6, 0], "sidewalk": [6, 2], "free": [6, 5]}
