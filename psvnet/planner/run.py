"""The steps of ``psvnet plan`` as library functions (the command only parses, calls and reports).

- :func:`route_configs`: the planner and route configs of a world from the ``planner`` params section.
- :func:`drive_routes`: the receding-horizon route on exact masks or a checkpoint's predictions, for one
  seed (outputs in ``out``) or several (``out/seed_<s>/`` + ``out/summary.json``).
- :func:`write_route_frames`: an unlabelled training set from the route world's training seeds, in the raw
  INDOOR layout that ``psvdata convert indoor`` prepares.
- :func:`plan_one`: one planning step on a mask file or on a checkpoint's prediction of a prepared frame.

Decision (``params.yaml`` ``planner.route``): the keys of :class:`~psvnet.planner.world.RouteConfig` describe
the ``plain`` world; the sub-sections ``outdoor`` and ``indoor`` override any of them for that world, and
their ``planner`` sub-section overrides the ``planner`` keys (camera, vehicle scale), so one file holds the
three worlds and every run saves the resolved configs beside its outputs.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from psvdata.config import build_config, to_dict
from psvdata.errors import ConfigError, DataError
from psvdata.io import write_json, write_png
from psvnet.planner.config import PlannerConfig
from psvnet.planner.plan import Goal, Planner, PlanResult, make_planner
from psvnet.planner.route import Predictor, RouteResult, run_route, view_of
from psvnet.planner.scene import Rays
from psvnet.planner.world import WORLDS, RouteConfig

SUMMARY_JSON = "summary.json"
CAMERA_JSON = "camera.json"  # psvdata.readers.indoor.CAMERA_FILE
WORLD_SECTIONS = tuple(w for w in WORLDS if w != "plain")
# The demo profile's world sections (params.yaml planner.route.outdoor / .indoor), used when a parameters
# file has none, so that a command run outside the repository drives the same worlds (one source of
# defaults; tests/test_faults_defaults.py checks that the two agree).
WORLD_DEFAULTS: dict[str, dict[str, Any]] = {'outdoor': {'planner': {'arc_length_m': 12.0},
             'image_size': [128, 416],
             'road_width_m': 8.0,
             'straight_m': 20.0,
             'bend_deg': 35.0,
             'bend_length_m': 25.0,
             'second_bend_deg': -35.0,
             'n_obstacles': 3,
             'obstacle_radius_m': [0.3, 0.5],
             'obstacle_height_m': [1.9, 2.5],
             'obstacle_offset_m': [1.0, 1.5],
             'n_parked': 3,
             'feature_every_m': 0.35,
             'wall_height_m': [2.0, 5.0],
             'max_steps': 80,
             'seeds': [3, 4, 5],
             'train_seeds': [100, 101, 102, 103],
             'frame_jitter_deg': 6.0,
             'depth_scale': 256.0},
 'indoor': {'planner': {'n_primitives': 21,
                        'max_curvature': 0.6,
                        'arc_length_m': 2.5,
                        'n_samples': 32,
                        'clearance_radius_m': 0.6,
                        'min_clearance_m': 0.35,
                        'bev_resolution_m': 0.03,
                        'fx': 525.0,
                        'fy': 525.0,
                        'cx': 319.5,
                        'cy': 239.5,
                        'image_size': [480, 640],
                        'camera_height_m': 0.8,
                        'camera_pitch_rad': 0.26},
            'image_size': [120, 160],
            'resolution_m': 0.02,
            'road_width_m': 2.4,
            'straight_m': 5.0,
            'bend_deg': 45.0,
            'bend_length_m': 4.0,
            'second_bend_deg': -45.0,
            'n_obstacles': 3,
            'obstacle_radius_m': [0.2, 0.25],
            'obstacle_height_m': [1.6, 1.85],
            'obstacle_offset_m': [0.35, 0.55],
            'n_parked': 2,
            'parked_size_m': [0.5, 1.0, 0.9],
            'wall_height_m': [2.5, 2.7],
            'feature_every_m': 3.0,
            'step_m': 0.4,
            'lookahead_m': 2.5,
            'goal_radius_m': 0.8,
            'max_steps': 90,
            'vehicle_width_m': 0.5,
            'vehicle_length_m': 0.6,
            'front_overhang_m': 0.3,
            'check_every_m': 0.05,
            'seeds': [3, 4, 5],
            'train_seeds': [100, 101, 102, 103, 104, 105],
            'frame_jitter_deg': 10.0,
            'depth_scale': 1000.0}}


def route_configs(section: dict[str, Any], world: str | None = None) -> tuple[PlannerConfig, RouteConfig]:
    """(planner, route) configs of ``world`` (None: ``planner.route.world``) from the ``planner`` section.

    Raises:
        ConfigError: unknown keys or world, bad values.
    """
    section = dict(section)
    route = dict(section.pop("route", None) or {})
    overrides = {name: dict(route.pop(name, None) or {}) for name in WORLD_SECTIONS}
    world = world or route.get("world", "plain")
    if world not in WORLDS:
        raise ConfigError(f"planner.route: world must be one of {WORLDS}, got {world!r}")
    own = overrides.get(world) or copy.deepcopy(WORLD_DEFAULTS.get(world, {}))
    planner_overrides = dict(own.pop("planner", None) or {})
    where = "planner" if world == "plain" else f"planner (with planner.route.{world}.planner)"
    planner = build_config(PlannerConfig, {**section, **planner_overrides}, where=where)
    where = "planner.route" if world == "plain" else f"planner.route (with planner.route.{world})"
    return planner, build_config(RouteConfig, {**route, **own, "world": world}, where=where)


@dataclass(frozen=True)
class RouteRun:
    """One driven route: its seed, the result and the folder its files went to."""

    seed: int
    result: RouteResult
    out: Path
    summary: dict[str, Any]


def drive_routes(planner_config: PlannerConfig, route_config: RouteConfig, out: str | Path, *,
                 seeds: tuple[int, ...] | None = None, predictor: Predictor | None = None,
                 source: dict[str, Any] | None = None, progress: bool = True) -> list[RouteRun]:
    """Drive the route of each seed and write its GIF, CSV, JSON and config.

    Args:
        seeds: route seeds; None: ``route_config.seeds``, or ``route_config.seed`` alone when that is empty.
            One seed given as ``route_config.seed`` writes into ``out``; otherwise each seed writes into
            ``out/seed_<s>/`` and ``out/summary.json`` lists them.
        predictor: the predict step (None: plan on the exact masks); ``source`` describes it in the JSON.
    """
    from psvnet.planner.files import write_route

    out = Path(out)
    multi = bool(seeds) or (seeds is None and bool(route_config.seeds))
    seeds = tuple(seeds) if seeds else (tuple(route_config.seeds) if seeds is None and route_config.seeds
                                          else (route_config.seed,))
    planner = make_planner(planner_config, route_config.image_size)
    runs = []
    for seed in seeds:
        config = dataclasses.replace(route_config, seed=int(seed))
        result = run_route(planner, config, predictor=predictor, keep_frames=True, progress=progress)
        where = out / f"seed_{seed}" if multi else out
        summary = write_route(where, planner_config, config, result, source=source)
        runs.append(RouteRun(int(seed), result, where, summary))
    if multi:
        write_json(out / SUMMARY_JSON, routes_summary(route_config.world, runs))
    return runs


def routes_summary(world: str, runs: list[RouteRun]) -> dict[str, Any]:
    """JSON summary of a multi-seed run: one entry per seed (its ``route.json``) and the totals."""
    entries = [{"seed": r.seed, "path": f"seed_{r.seed}", **r.summary} for r in runs]
    return {"world": world, "mask_source": entries[0]["mask_source"] if entries else None,
            "seeds": [r.seed for r in runs], "reached": sum(e["status"] == "reached" for e in entries),
            "collisions": sum(e["collisions"] for e in entries), "runs": entries}


def write_route_frames(planner_config: PlannerConfig, route_config: RouteConfig, out: str | Path, *,
                       seeds: tuple[int, ...] | None = None, progress: bool = True) -> int:
    """Render the unlabelled training frames of the route world into a raw INDOOR tree.

    Each training seed (``route_config.train_seeds`` or ``seeds``; never one of the test ``route_config.seeds``)
    is a different world; its route is driven on the exact masks and every driven pose is rendered once more
    with a seeded heading jitter of up to ``frame_jitter_deg``. Written (``psvdata.readers.indoor``)::

        <out>/<world>_seed<s>/rgb/<stem>.png     8-bit RGB at the route's image size
        <out>/<world>_seed<s>/depth/<stem>.png   uint16 exact Z-depth x depth_scale (0: sky)
        <out>/<world>_seed<s>/camera.json        fx, fy, cx, cy, depth_scale, camera_height_m, camera_pitch_rad

    Returns:
        the number of frames written.

    Raises:
        ConfigError: no training seed, or a training seed that is also a test seed.
    """
    from psvdata.synth.render import frame_rng

    seeds = tuple(seeds) if seeds else tuple(route_config.train_seeds)
    if not seeds:
        raise ConfigError("planner.route: no train_seeds to render training frames from (set train_seeds or "
                          "pass --seeds)")
    shared = sorted(set(seeds) & set(route_config.seeds))
    if shared:
        raise ConfigError(f"route training frames: seeds {shared} are test routes (planner.route seeds "
                          f"{list(route_config.seeds)}); the test route is never trained on")
    out = Path(out)
    planner = make_planner(planner_config, route_config.image_size)
    rays = Rays.from_camera(planner.camera)
    camera = {"fx": float(rays.K[0, 0]), "fy": float(rays.K[1, 1]), "cx": float(rays.K[0, 2]),
              "cy": float(rays.K[1, 2]), "depth_scale": route_config.depth_scale,
              "camera_height_m": planner_config.camera_height_m, "camera_pitch_rad": planner_config.camera_pitch_rad}
    written = 0
    for seed in tqdm(seeds, desc=f"route frames {route_config.world}", unit="route", disable=not progress):
        config = dataclasses.replace(route_config, seed=int(seed))
        result = run_route(planner, config, progress=False)
        sequence = out / f"{config.world}_seed{seed}"
        rng = frame_rng(int(seed), f"route_{config.world}_frames", "jitter")
        for i, pose in enumerate(result.trajectory):
            jitter = np.radians(rng.uniform(-1.0, 1.0) * config.frame_jitter_deg)
            view = view_of(result.world, pose + (0.0, 0.0, jitter), rays, int(seed), f"train_{i}")
            depth = np.clip(np.round(view.depth.astype(np.float64) * config.depth_scale), 0, 65535).astype(np.uint16)
            write_png(sequence / "rgb" / f"{i:06d}.png", view.rgb)
            write_png(sequence / "depth" / f"{i:06d}.png", depth)
            written += 1
        write_json(sequence / CAMERA_JSON, camera)
    write_json(out / "route_frames.json", {"world": route_config.world, "seeds": list(seeds), "frames": written,
                                           "planner": to_dict(planner_config), "route": to_dict(route_config)})
    return written


def plan_one(config: PlannerConfig, goal: Goal, *, mask_path: Path | None = None, image_path: Path | None = None,
             calib_path: Path | None = None, calib_size: tuple[int, int] | None = None,
             checkpoint: Path | None = None, prepared: Path | None = None, split: str = "test",
             frame: str | None = None) -> tuple[Any, Planner, PlanResult]:
    """One planning step on ``mask_path`` (with an optional picture and calibration) or on ``checkpoint``'s
    prediction of a frame of ``prepared``; returns (the :class:`~psvnet.planner.files.PlanInput`, planner,
    result).

    Raises:
        DataError: unreadable or inconsistent inputs; ValueError: the mask and the calibration disagree.
    """
    from psvdata.io import read_png
    from psvnet.planner.files import PlanInput, input_from_checkpoint, plan_input, read_mask

    if checkpoint is not None:
        if prepared is None:
            raise ValueError("--checkpoint needs --input (a prepared folder)")
        item = input_from_checkpoint(checkpoint, prepared, split, frame)
    else:
        mask = read_mask(mask_path)
        image = None if image_path is None else read_png(image_path, mode="rgb")
        if image is not None and image.shape[:2] != mask.shape:
            raise DataError(image_path, f"an image of the mask's size {mask.shape}", f"size {image.shape[:2]}")
        calib = None if calib_path is None else read_checked_calib(calib_path, calib_size or mask.shape)
        item = PlanInput(mask, image, calib, calib_size,
                         {"mask": str(mask_path), "image": None if image_path is None else str(image_path),
                          "calib": None if calib_path is None else str(calib_path)})
    planner, result = plan_input(config, item, goal)
    return item, planner, result


def read_checked_calib(path: Path, image_size: tuple[int, int]) -> dict:
    """The calibration of ``--calib`` when every number in it is finite and its ``K`` (and ``P2``, when present)
    is a valid pinhole matrix for an image of ``image_size`` = (H, W), principal point within its central
    half (:func:`psvdata.readers.base.check_intrinsics`: a calibration of another image size fails), else a
    DataError naming the file."""
    from psvdata.readers.base import check_finite, check_intrinsics
    from psvnet.planner.files import read_calib

    try:
        calib = read_calib(path)
    except DataError:
        raise
    except (ValueError, TypeError) as exc:  # a JSON value that is not a number or a matrix of numbers
        raise DataError(path, "numbers (or matrices of numbers) as calibration values", str(exc)) from exc
    if "K" not in calib:
        raise DataError(path, "a calibration with 'K' (3x3)", f"keys {sorted(calib)}")
    for key, value in calib.items():
        if isinstance(value, np.ndarray) or isinstance(value, (int, float)) and not isinstance(value, bool):
            check_finite(path, key, value)
    if np.shape(calib["K"]) != (3, 3):
        raise DataError(path, "'K' of shape 3x3", f"shape {np.shape(calib['K'])}")
    check_intrinsics(path, calib["K"], image_size)
    if "P2" in calib:
        if np.size(calib["P2"]) != 12:
            raise DataError(path, "'P2' of shape 3x4", f"shape {np.shape(calib['P2'])}")
        check_intrinsics(path, np.reshape(calib["P2"], (3, 4))[:, :3], image_size, key="P2")
    return calib
