"""Synthetic INDOOR RGB-D sequences: rooms with floor, walls and furniture, no labels in the raw tree.

Raw tree written under ``out`` (data-spec section 4; our layout)::

    <sequence>/rgb/<stem>.png       8-bit RGB, width x height (default 640 x 480)
    <sequence>/depth/<stem>.png     uint16 depth, metres = value / depth_scale (1000: millimetres), 0 = none
    <sequence>/camera.json          {"fx", "fy", "cx", "cy", "depth_scale": 1000.0,
                                     "camera_height_m", "camera_pitch_rad"}

Decisions: a sequence is one room seen from ``frames_per_sequence`` poses of one RGB-D camera (fixed
height and pitch, as on a robot, so camera.json holds them); stems are 6-digit frame numbers. Depth
noise follows structured-light sensors: sigma = ``depth_noise_k`` z^2, spatially correlated over
``depth_noise_corr_px`` (the sensor matches its speckle pattern over a window, so neighbouring
errors are alike; measured on the demo rooms at the 96 x 128 network input: independent noise leaves
1.5 % of the cells non-flat in SNE normals against 66 % in the exact normals, 4 px correlation 59 %),
no depth nearer than
``min_depth_m`` or beyond ``max_depth_m``, random blob holes. The truth label marks the floor as
navigable.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psvdata.errors import ConfigError
from psvdata.io import write_json, write_png
from psvdata.labels import NAVIGABLE, NON_NAVIGABLE
from psvdata.readers.indoor import CAMERA_FILE, DEPTH_DIR, RGB_DIR
from psvdata.synth.camera import CAM_FROM_BODY, Pinhole, body_attitude
from psvdata.synth.raycast import Scene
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

WOODS = ((0.55, 0.38, 0.22), (0.72, 0.58, 0.40), (0.35, 0.24, 0.16), (0.85, 0.85, 0.82), (0.30, 0.30, 0.33),
         (0.55, 0.15, 0.12), (0.20, 0.30, 0.45))


@dataclass(frozen=True)
class IndoorSynthConfig:
    """``psvdata synth indoor`` parameters (params.yaml ``synth.indoor``); demo-sized defaults."""

    frames: int = 6
    frames_per_sequence: int = 3
    width: int = 640
    height: int = 480
    fx: float = 525.0
    seed: int = 3
    jobs: int = 1
    depth_scale: float = 1000.0
    depth_noise_k: float = 0.0015
    depth_noise_corr_px: float = 4.0
    min_depth_m: float = 0.3
    max_depth_m: float = 8.0
    hole_fraction: float = 0.03

    def __post_init__(self) -> None:
        if self.frames < 0 or self.frames_per_sequence < 1 or self.width < 16 or self.height < 16:
            raise ConfigError(f"synth.indoor: frames >= 0, frames_per_sequence >= 1, image >= 16x16 expected: {self}")
        if self.depth_noise_k < 0 or self.depth_noise_corr_px < 0:
            raise ConfigError(f"synth.indoor: depth_noise_k and depth_noise_corr_px >= 0 expected, got "
                              f"{self.depth_noise_k}, {self.depth_noise_corr_px}")


def room_scene(rng: np.random.Generator) -> tuple[Scene, tuple[float, float, float], list[tuple]]:
    """A random furnished room -> (scene, room size (Lx, Ly, Lz), furniture footprints [(x0, y0, x1, y1)])."""
    scene = Scene()
    size = (rng.uniform(4.0, 8.0), rng.uniform(3.5, 6.5), rng.uniform(2.5, 3.0))
    wall = rng.uniform(0.85, 1.05, 3) * np.array([1.0, rng.uniform(0.9, 1.05), rng.uniform(0.85, 1.0)])
    scene.room((0.0, 0.0, 0.0), size, (mat("floor"), mat("wall"), mat("ceiling")), tint=wall)
    footprints = []
    for _ in range(int(rng.integers(4, 9))):
        kind = rng.random()
        w, d = rng.uniform(0.5, 2.0), rng.uniform(0.4, 1.0)
        against = rng.integers(4)
        if against == 0:
            x0, y0 = rng.uniform(0, size[0] - w), 0.0
        elif against == 1:
            x0, y0 = rng.uniform(0, size[0] - w), size[1] - d
        elif against == 2:
            w, d = d, w
            x0, y0 = 0.0, rng.uniform(0, max(size[1] - d, 0.01))
        else:
            w, d = d, w
            x0, y0 = size[0] - w, rng.uniform(0, max(size[1] - d, 0.01))
        if kind < 0.25:  # middle table
            x0, y0 = rng.uniform(1.0, size[0] - 2.0), rng.uniform(1.0, size[1] - 2.0)
        colour = WOODS[int(rng.integers(len(WOODS)))]
        hgt = rng.uniform(0.4, 2.0) if kind >= 0.25 else rng.uniform(0.7, 0.8)
        if kind < 0.25:
            scene.box((x0, y0, hgt - 0.04), (x0 + w, y0 + d, hgt), mat("furniture"), colour)
            for lx, ly in ((x0, y0), (x0 + w - 0.05, y0), (x0, y0 + d - 0.05), (x0 + w - 0.05, y0 + d - 0.05)):
                scene.box((lx, ly, 0.0), (lx + 0.05, ly + 0.05, hgt - 0.04), mat("furniture"), colour)
        else:
            scene.box((x0, y0, 0.0), (x0 + w, y0 + d, hgt), mat("furniture"), colour)
        footprints.append((x0, y0, x0 + w, y0 + d))
    for _ in range(int(rng.integers(0, 3))):
        x, y = rng.uniform(0.3, size[0] - 0.3), rng.uniform(0.3, size[1] - 0.3)
        scene.cylinder(x, y, rng.uniform(0.12, 0.25), 0.0, rng.uniform(0.3, 0.6), mat("furniture"),
                       WOODS[int(rng.integers(len(WOODS)))])
        footprints.append((x - 0.25, y - 0.25, x + 0.25, y + 0.25))
    light = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), 1.0])
    scene.meta["sun"] = light / np.linalg.norm(light)
    return scene, size, footprints


def _free(x: float, y: float, size, footprints, margin: float = 0.4) -> bool:
    if not (margin < x < size[0] - margin and margin < y < size[1] - margin):
        return False
    return all(not (a - margin < x < c + margin and b - margin < y < d + margin) for a, b, c, d in footprints)


def make_indoor_frame(cfg: IndoorSynthConfig, sequence: str, frame: int):
    """Render one frame -> (camera json, view, depth uint16, truth label)."""
    seq_rng = frame_rng(cfg.seed, "indoor", sequence)
    scene, size, footprints = room_scene(seq_rng)
    cam_h, pitch = float(seq_rng.uniform(0.4, 1.2)), float(seq_rng.uniform(np.deg2rad(8), np.deg2rad(25)))
    rng = frame_rng(cfg.seed, "indoor", f"{sequence}/{frame}")
    x, y = size[0] / 2, size[1] / 2
    for _ in range(200):
        x, y = rng.uniform(0, size[0]), rng.uniform(0, size[1])
        if _free(x, y, size, footprints):
            break
    yaw = float(np.arctan2(size[1] / 2 - y, size[0] / 2 - x) + rng.normal(0, 0.6))
    R_wc = body_attitude(0.0, pitch, yaw)
    K = np.array([[cfg.fx, 0.0, (cfg.width - 1) / 2], [0.0, cfg.fx, (cfg.height - 1) / 2], [0.0, 0.0, 1.0]])
    R = CAM_FROM_BODY @ R_wc.T
    cam = Pinhole(K, cfg.width, cfg.height, R, -R @ np.array([x, y, cam_h]))
    view = render_view(scene, cam, rng, shadows=False, haze_m=1e6, noise=0.01)
    z = view.depth.astype(float)
    z = z + correlated_noise(rng, z.shape, cfg.depth_noise_corr_px) * cfg.depth_noise_k * z * z
    ok = (view.depth >= cfg.min_depth_m) & (view.depth <= cfg.max_depth_m)
    ok &= ~blob_mask(rng, cfg.height, cfg.width, cfg.hole_fraction)
    depth = np.where(ok, np.clip(np.round(z * cfg.depth_scale), 1, 65535), 0).astype(np.uint16)
    label = label_from_materials(view.material, {"floor": NAVIGABLE}, NON_NAVIGABLE, NON_NAVIGABLE)
    camera_json = {"fx": cfg.fx, "fy": cfg.fx, "cx": float(K[0, 2]), "cy": float(K[1, 2]),
                   "depth_scale": cfg.depth_scale, "camera_height_m": round(cam_h, 6),
                   "camera_pitch_rad": round(pitch, 6)}
    return camera_json, view, depth, label


def _task(task: tuple) -> str:
    cfg, out, truth, sequence, frame = task
    camera_json, view, depth, label = make_indoor_frame(cfg, sequence, frame)
    stem = f"{frame:06d}"
    write_png(out / sequence / RGB_DIR / f"{stem}.png", view.rgb)
    write_png(out / sequence / DEPTH_DIR / f"{stem}.png", depth)
    if frame == 0:
        write_json(out / sequence / CAMERA_FILE, camera_json)
    if truth is not None:
        write_truth(truth, f"{sequence}/{stem}", view, label)
    return f"{sequence}/{stem}"


def synth_indoor(cfg: IndoorSynthConfig, out: str | Path, truth: str | Path | None = None,
                 progress: bool = True) -> Summary:
    """Write synthetic INDOOR sequences under ``out`` (and exact truth under ``truth``)."""
    out = Path(out)
    truth = Path(truth) if truth is not None else None
    elapsed = timer()
    tasks = [(cfg, out, truth, f"room_{i // cfg.frames_per_sequence:03d}", i % cfg.frames_per_sequence)
             for i in range(cfg.frames)]
    frames = run_frames("indoor", tasks, _task, cfg.jobs, progress)
    if truth is not None:
        write_json(truth / "truth.json", {"dataset": "indoor", "config": saved_config(cfg), "frames": frames,
                                          "layout": TRUTH_LAYOUT})
    return Summary("indoor", len(frames), out, truth, elapsed())
