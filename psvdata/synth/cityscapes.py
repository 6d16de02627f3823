"""Synthetic Cityscapes: ``leftImg8bit``, ``disparity``, ``camera`` and ``gtFine`` in the real format.

Raw tree written under ``out`` (data-spec section 2), cities as folders, splits ``train`` and ``val``::

    leftImg8bit/<split>/<city>/<city>_<seq>_000019_leftImg8bit.png    RGB, width x height
    disparity/<split>/<city>/<city>_<seq>_000019_disparity.png        uint16, p = 256 d + 1, 0 invalid
    camera/<split>/<city>/<city>_<seq>_000019_camera.json             {"extrinsic": {...}, "intrinsic": {...}}
    gtFine/<split>/<city>/<city>_<seq>_000019_gtFine_labelIds.png      uint8 real label ids

Decisions:
- Image size is a parameter (real 2048 x 1024; demo 1024 x 512). The camera json holds the
  intrinsics of the written size (fx, fy, u0, v0 scaled about pixel centres), so
  ``Z = baseline fx / d`` holds for the written files. Each city has its own calibration (baseline
  about 0.21 m, fx about 2262 px at full size, pitch about 0.04 rad, camera about 1.2 m high).
- Disparity ``d = baseline fx / Z`` plus Gaussian noise of std ``disparity_sigma_px`` that is spatially
  correlated over ``disparity_corr_px`` (white noise blurred by a Gaussian of that std, rescaled to
  the std): Cityscapes' disparity comes from semi-global matching, whose cost aggregation makes the
  error piecewise smooth, not independent per pixel. Measured on the demo frames (768 x 384, 64 x 128
  network input): with independent noise of 0.15 px, SNE normals from the decoded depth are flat on
  99.7 % of the non-road cells (noise swamps every depth gradient; the exact depth gives 22 %
  flat, 78 % non-flat), with 4 px correlation 61 % flat, so walls, cars and poles stay visible to
  the normal-based methods (all three use normals) as they are in real SGM output. Invalid (0) for the
  sky, beyond ``max_depth_m``, in a band at the left border (no stereo match) and in random blobs
  (``hole_fraction``); the ego-vehicle hood (label id 1) keeps its (spurious) disparity.
- Labels: road 7, sidewalk and curbs 8, building 11, fence 13, pole 17, vegetation (trees) 21,
  terrain (grass) 22, sky 23, person 24, car 26, ego vehicle 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psvdata.errors import ConfigError
from psvdata.io import write_json, write_png
from psvdata.labels import CITYSCAPES_ID, CITYSCAPES_ROAD_ID, NAVIGABLE, NON_NAVIGABLE
from psvdata.readers.cityscapes import (
    CAMERA_DIR,
    CAMERA_SUFFIX,
    DISPARITY_DIR,
    DISPARITY_SUFFIX,
    GT_DIR,
    GT_SUFFIX,
    IMAGE_DIR,
    IMAGE_SUFFIX,
)
from psvdata.synth.camera import CAM_FROM_BODY, Pinhole, body_attitude, scaled_K
from psvdata.synth.render import (
    TRUTH_LAYOUT,
    Summary,
    frame_rng,
    label_from_materials,
    render_view,
    run_frames,
    saved_config,
    timer,
    write_truth,
)
from psvdata.synth.sensor import blob_mask, correlated_noise
from psvdata.synth.shading import mat
from psvdata.synth.urban import street_scene

BASE_WIDTH, BASE_HEIGHT = 2048, 1024
CITIES = {"train": ("aachen", "bochum", "bremen", "hamburg"), "val": ("frankfurt", "lindau", "munster")}
LABEL_IDS = {
    "road": CITYSCAPES_ID["road"], "sidewalk": CITYSCAPES_ID["sidewalk"], "curb": CITYSCAPES_ID["sidewalk"],
    "grass": CITYSCAPES_ID["terrain"], "building": CITYSCAPES_ID["building"], "car": CITYSCAPES_ID["car"],
    "car_cabin": CITYSCAPES_ID["car"], "foliage": CITYSCAPES_ID["vegetation"], "trunk": CITYSCAPES_ID["vegetation"],
    "pole": CITYSCAPES_ID["pole"], "person": CITYSCAPES_ID["person"], "skin": CITYSCAPES_ID["person"],
    "fence": CITYSCAPES_ID["fence"], "ego": CITYSCAPES_ID["ego vehicle"],
}


@dataclass(frozen=True)
class CityscapesSynthConfig:
    """``psvdata synth cityscapes`` parameters (params.yaml ``synth.cityscapes``); demo-sized defaults.

    ``frames`` / ``val_frames``: frames in train / val, spread over the split's cities.
    """

    frames: int = 48
    val_frames: int = 30
    width: int = 768
    height: int = 384
    seed: int = 1
    jobs: int = 1
    shadows: bool = True
    disparity_sigma_px: float = 0.15
    disparity_corr_px: float = 4.0
    hole_fraction: float = 0.04
    left_band: float = 0.06
    max_depth_m: float = 150.0

    def __post_init__(self) -> None:
        if self.frames < 0 or self.val_frames < 0 or self.width < 16 or self.height < 16:
            raise ConfigError(f"synth.cityscapes: frames >= 0 and an image of at least 16x16 expected, got {self}")
        if self.disparity_sigma_px < 0 or self.disparity_corr_px < 0:
            raise ConfigError(f"synth.cityscapes: disparity_sigma_px and disparity_corr_px >= 0 expected, got "
                              f"{self.disparity_sigma_px}, {self.disparity_corr_px}")


def city_camera(seed: int, city: str, width: int, height: int) -> dict:
    """The camera json of one city (intrinsics for the written image size)."""
    rng = frame_rng(seed, "cityscapes-camera", city)
    K = scaled_K(np.array([[2262.52 * rng.uniform(0.995, 1.005), 0.0, 1096.98 + rng.normal(0, 8)],
                           [0.0, 2265.30 * rng.uniform(0.995, 1.005), 513.137 + rng.normal(0, 4)],
                           [0.0, 0.0, 1.0]]), width / BASE_WIDTH, height / BASE_HEIGHT)
    return {
        "extrinsic": {"baseline": round(0.209313 + rng.normal(0, 0.003), 6),
                      "pitch": round(rng.uniform(0.03, 0.05), 6), "roll": 0.0, "x": 1.7,
                      "y": round(rng.uniform(0.05, 0.3), 6), "yaw": round(rng.normal(0, 0.01), 6),
                      "z": round(rng.uniform(1.18, 1.26), 6)},
        "intrinsic": {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "u0": float(K[0, 2]), "v0": float(K[1, 2])},
    }


def _camera(camera_json: dict, width: int, height: int, rng: np.random.Generator) -> tuple[Pinhole, np.ndarray]:
    """Random vehicle pose -> (camera, vehicle origin in the world); the camera sits near world x = 0."""
    e, i = camera_json["extrinsic"], camera_json["intrinsic"]
    K = np.array([[i["fx"], 0.0, i["u0"]], [0.0, i["fy"], i["v0"]], [0.0, 0.0, 1.0]])
    R_wb = body_attitude(rng.normal(0, np.deg2rad(0.3)), rng.normal(0, np.deg2rad(0.4)), rng.normal(0, np.deg2rad(1.5)))
    R_w_cam = R_wb @ body_attitude(e["roll"], e["pitch"], e["yaw"])
    vehicle = np.array([-e["x"], rng.normal(0, 0.3), 0.0])
    centre = R_wb @ np.array([e["x"], e["y"], e["z"]]) + vehicle
    R = CAM_FROM_BODY @ R_w_cam.T
    return Pinhole(K, width, height, R, -R @ centre), vehicle


def disparity_png(depth: np.ndarray, camera_json: dict, rng: np.random.Generator, cfg: CityscapesSynthConfig
                  ) -> np.ndarray:
    """(H, W) uint16 disparity ``p = 256 d + 1`` with noise and holes (0 invalid) from Z-depth (H, W)."""
    fx, b = camera_json["intrinsic"]["fx"], camera_json["extrinsic"]["baseline"]
    h, w = depth.shape
    valid = (depth > 0) & (depth < cfg.max_depth_m)
    d = np.where(valid, b * fx / np.where(valid, depth, 1.0), 0.0)
    d = d + cfg.disparity_sigma_px * correlated_noise(rng, d.shape, cfg.disparity_corr_px)
    blobs = blob_mask(rng, h, w, cfg.hole_fraction)
    valid &= ~blobs & (d > 0)
    valid[:, : int(round(cfg.left_band * w))] = False
    p = np.where(valid, np.clip(np.round(256.0 * d + 1.0), 2, 65535), 0)
    return p.astype(np.uint16)


def _hood(scene, camera_json: dict, vehicle: np.ndarray) -> None:
    """The ego vehicle's bonnet: 1.6 m ahead of the camera, 0.38 m below it (label id 1)."""
    e = camera_json["extrinsic"]
    scene.box(vehicle + (e["x"] - 1.0, -0.95, 0.3), vehicle + (e["x"] + 1.6, 0.95, e["z"] - 0.38), mat("ego"))


def make_cityscapes_frame(cfg: CityscapesSynthConfig, split: str, city: str, seq: int):
    """Render one frame -> (stem, camera json, view, label ids, disparity, truth label)."""
    stem = f"{city}_{seq:06d}_000019"
    rng = frame_rng(cfg.seed, "cityscapes", f"{split}/{stem}")
    scene, _ = street_scene(rng, "cityscapes")
    camera_json = city_camera(cfg.seed, city, cfg.width, cfg.height)
    cam, vehicle = _camera(camera_json, cfg.width, cfg.height, rng)
    _hood(scene, camera_json, vehicle)
    view = render_view(scene, cam, rng, shadows=cfg.shadows, haze_m=300.0)
    ids = label_from_materials(view.material, LABEL_IDS, CITYSCAPES_ID["unlabeled"], CITYSCAPES_ID["sky"])
    disp = disparity_png(view.depth, camera_json, rng, cfg)
    label = np.where(ids == CITYSCAPES_ROAD_ID, NAVIGABLE, NON_NAVIGABLE).astype(np.uint8)
    return stem, camera_json, view, ids, disp, label


def _task(task: tuple) -> str:
    cfg, out, truth, split, city, seq = task
    stem, camera_json, view, ids, disp, label = make_cityscapes_frame(cfg, split, city, seq)
    rel = f"{split}/{city}/{stem}"
    write_png(out / IMAGE_DIR / f"{rel}{IMAGE_SUFFIX}", view.rgb)
    write_png(out / DISPARITY_DIR / f"{rel}{DISPARITY_SUFFIX}", disp)
    write_json(out / CAMERA_DIR / f"{rel}{CAMERA_SUFFIX}", camera_json)
    write_png(out / GT_DIR / f"{rel}{GT_SUFFIX}", ids)
    if truth is not None:
        write_truth(truth, rel, view, label)
    return rel


def synth_cityscapes(cfg: CityscapesSynthConfig, out: str | Path, truth: str | Path | None = None,
                     progress: bool = True) -> Summary:
    """Write a synthetic Cityscapes tree under ``out`` (and exact truth under ``truth``)."""
    out = Path(out)
    truth = Path(truth) if truth is not None else None
    elapsed = timer()
    tasks = []
    for split, n in (("train", cfg.frames), ("val", cfg.val_frames)):
        cities = CITIES[split]
        for i in range(n):
            tasks.append((cfg, out, truth, split, cities[i % len(cities)], i // len(cities)))
    frames = run_frames("cityscapes", tasks, _task, cfg.jobs, progress)
    if truth is not None:
        write_json(truth / "truth.json", {"dataset": "cityscapes", "config": saved_config(cfg), "frames": frames,
                                          "layout": TRUTH_LAYOUT})
    return Summary("cityscapes", len(frames), out, truth, elapsed())
