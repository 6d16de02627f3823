"""Synthetic ORFD (off-road freespace): terrain, a dirt track, vegetation and rocks, in the real format.

Raw tree written under ``out`` (data-spec section 3)::

    {training,validation,testing}/<sequence>/image_data/<ts>.png          RGB, width x height (1280 x 720)
                                            /dense_depth/<ts>.png         uint16, metres = v / 256, 0 = none
                                            /sparse_depth/<ts>.png        projected LiDAR, same encoding
                                            /lidar_data/<ts>.bin          float32 x, y, z, intensity, ring
                                            /calib/<ts>.txt               cam_K, cam_RT, lidar_R, lidar_T
                                            /gt_image/<ts>_fillcolor.png  255 track / 0 other / 128 sky

Decisions:
- A sequence is one scene (terrain height field, a winding track, bushes, trees, rocks) driven along
  the track, one frame every ``frame_step_m``; ``<ts>`` are 13-digit millisecond timestamps 100 ms
  apart; sequence names look like the real ones (``y0613_1242``).
- Vehicle frame as in the real ``cam_RT``: x right, y forward, z up, origin at the LiDAR.
  ``cam_RT`` (4x4, vehicle -> camera), ``lidar_R``/``lidar_T`` (LiDAR -> vehicle: the sensor is mounted
  turned by about 180 degrees, as in the real files), ``cam_K`` scaled with the image size about pixel
  centres. Calib lines are written like the real files (``key: v v v `` with a trailing space, no
  final newline).
- LiDAR: 40 beams from +7 to -16 degrees (a Pandar40-class sensor), 0.2 degree azimuth step,
  2 cm noise, 6 % dropouts; points in the LiDAR frame; intensity 0..255, ring = beam index.
- ``dense_depth`` is the exact ray-cast depth up to ``max_depth_m`` (100 m) quantised to 1/256 m;
  ``sparse_depth`` is the scan projected with nearest-point-per-pixel.
- GT: the track surface 255, other terrain, rocks and vegetation 0, sky 128.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

from psvdata.errors import ConfigError
from psvdata.io import write_bytes, write_json, write_png, write_text
from psvdata.labels import NAVIGABLE, NON_NAVIGABLE, ORFD_NON_TRAVERSABLE, ORFD_SKY, ORFD_TRAVERSABLE
from psvdata.readers.orfd import (
    CALIB_DIR,
    DENSE_DIR,
    GT_DIR,
    GT_SUFFIX,
    IMAGE_DIR,
    LIDAR_DIR,
    SPARSE_DIR,
    SPLITS,
    OrfdCalib,
)
from psvdata.synth.camera import Pinhole, SpinningLidar, body_attitude, rot_x, rot_z, scaled_K
from psvdata.synth.raycast import Scene, height, track_centre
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
from psvdata.synth.shading import REFLECTANCE, mat

BASE_WIDTH, BASE_HEIGHT = 1280, 720
BASE_K = np.array([[1487.752825, 0.0, 625.011716], [0.0, 1471.063437, 376.483801], [0.0, 0.0, 1.0]])
# World-from-vehicle axes: vehicle x right = world -y, y forward = world x, z up = world z.
WORLD_FROM_VEHICLE = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
# Camera axes (x right, y down, z forward) from vehicle axes (x right, y forward, z up).
CAM_FROM_VEHICLE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class OrfdSynthConfig:
    """``psvdata synth orfd`` parameters (params.yaml ``synth.orfd``); demo-sized defaults.

    ``frames`` / ``val_frames`` / ``test_frames``: frames in training / validation / testing, cut into
    sequences of ``frames_per_sequence``.
    """

    frames: int = 4
    val_frames: int = 2
    test_frames: int = 40
    frames_per_sequence: int = 4
    width: int = 640
    height: int = 360
    seed: int = 2
    jobs: int = 1
    shadows: bool = True
    frame_step_m: float = 1.5
    max_depth_m: float = 100.0
    lidar_beams: int = 40
    lidar_elev_max_deg: float = 7.0
    lidar_elev_min_deg: float = -16.0
    lidar_az_step_deg: float = 0.2
    lidar_sigma_m: float = 0.02
    lidar_dropout: float = 0.06

    def __post_init__(self) -> None:
        if min(self.frames, self.val_frames, self.test_frames) < 0 or self.frames_per_sequence < 1:
            raise ConfigError(f"synth.orfd: frame counts >= 0 and frames_per_sequence >= 1 expected, got {self}")
        if self.width < 16 or self.height < 16:
            raise ConfigError(f"synth.orfd: image of at least 16x16 expected, got {self.width}x{self.height}")

    def lidar(self) -> SpinningLidar:
        """The simulated scanner."""
        return SpinningLidar(self.lidar_beams, self.lidar_elev_max_deg, self.lidar_elev_min_deg,
                             self.lidar_az_step_deg, self.lidar_sigma_m, self.lidar_dropout, 1.0, 120.0)


def offroad_scene(rng: np.random.Generator) -> tuple[Scene, int]:
    """A random off-road scene -> (scene, terrain object index). The track starts near y = 0."""
    scene = Scene()
    s = 0.5
    x0, y0, nx, ny = -20.0, -60.0, 400, 240
    xs = x0 + s * np.arange(nx)
    ys = y0 + s * np.arange(ny)
    X, Y = np.meshgrid(xs, ys)
    amps = rng.uniform(2.0, 6.0, 2) * rng.choice([-1, 1], 2)
    waves = 2 * np.pi / rng.uniform(40.0, 120.0, 2)
    phases = rng.uniform(0, 2 * np.pi, 2)
    offset = -float(np.sum(amps * np.sin(phases)))
    half = float(rng.uniform(1.6, 2.8))
    track = (tuple(amps), tuple(waves), tuple(phases), offset, half)
    dist = np.abs(Y - track_centre(track, X))
    base = gaussian_filter(rng.normal(0, 1, (ny, nx)), 40) * 60.0 + 0.01 * rng.normal() * X
    medium = gaussian_filter(rng.normal(0, 1, (ny, nx)), 8) * rng.uniform(4.0, 9.0)
    rough = gaussian_filter(rng.normal(0, 1, (ny, nx)), 1.5) * rng.uniform(0.4, 0.8)
    w = np.clip((dist - half) / 4.0, 0.0, 1.0)
    w = w * w * (3 - 2 * w)
    hills = np.zeros_like(X)
    for _ in range(int(rng.integers(3, 7))):
        cx, cy = rng.uniform(40, 180), rng.choice([-1, 1]) * rng.uniform(25, 60)
        r = rng.uniform(15, 40)
        hills += rng.uniform(3, 12) * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * r * r))
    ruts = 0.04 * np.cos(np.pi * np.clip((Y - track_centre(track, X)) / half, -1, 1) * 2.0)
    z = base + w * (medium + rough + hills) + (1 - w) * ruts
    z -= z[int((0 - y0) / s), int((0 - x0) / s)]
    terrain = scene.heightfield(x0, y0, s, z, mat("offroad"), t_max=150.0, track=track, track_material=mat("dirt"))
    hf = scene.objects[terrain]
    # Obstacles off the track: bushes, trees, rocks (more of them farther from the track).
    for _ in range(int(rng.integers(40, 90))):
        x = rng.uniform(2.0, 150.0)
        side = rng.choice([-1.0, 1.0])
        y = float(track_centre(track, np.array([x]))[0] + side * (half + rng.exponential(6.0) + 0.8))
        g = float(height(hf, np.array([[x, y]]))[0])
        kind = rng.random()
        if kind < 0.45:
            r = rng.uniform(0.5, 1.6)
            scene.ellipsoid((x, y, g + 0.3 * r), (r * rng.uniform(0.8, 1.4), r, r * rng.uniform(0.6, 1.0)),
                            mat("bush"), tint=np.ones(3) * rng.uniform(0.7, 1.2))
        elif kind < 0.75:
            trunk = rng.uniform(2.0, 4.0)
            scene.cylinder(x, y, rng.uniform(0.1, 0.25), g - 0.3, g + trunk + 0.5, mat("trunk"))
            r = rng.uniform(1.5, 3.5)
            scene.ellipsoid((x, y, g + trunk + r * 0.7), (r, r, r * rng.uniform(1.0, 1.6)), mat("foliage"),
                            tint=np.array([rng.uniform(0.7, 1.1), rng.uniform(0.8, 1.2), rng.uniform(0.6, 1.0)]))
        else:
            r = rng.uniform(0.25, 1.1)
            scene.ellipsoid((x, y, g), (r * rng.uniform(0.8, 1.5), r, r * rng.uniform(0.5, 0.9)), mat("rock"),
                            tint=np.ones(3) * rng.uniform(0.75, 1.2))
    sun_el, sun_az = rng.uniform(np.deg2rad(20), np.deg2rad(60)), rng.uniform(0, 2 * np.pi)
    scene.meta["sun"] = np.array([np.cos(sun_el) * np.cos(sun_az), np.cos(sun_el) * np.sin(sun_az), np.sin(sun_el)])
    scene.meta["clouds"] = float(rng.uniform(0.3, 0.8))
    scene.meta["track"] = track
    return scene, terrain


def orfd_calib(rng: np.random.Generator, K: np.ndarray) -> OrfdCalib:
    """The calibration of one sequence with intrinsics ``K``: a camera pitched down about 6-7 degrees,
    0.1 m ahead of and 0.15 m below the LiDAR."""
    pitch = np.deg2rad(rng.uniform(5.5, 7.5))
    R = rot_x(pitch) @ CAM_FROM_VEHICLE @ rot_z(np.deg2rad(rng.normal(0, 1.0)))
    centre = np.array([rng.normal(0, 0.02), 0.1, -0.15])
    cam_RT = np.eye(4)
    cam_RT[:3, :3] = R
    cam_RT[:3, 3] = -R @ centre
    lidar_R = rot_z(np.pi + np.deg2rad(rng.normal(4.8, 0.5))) @ rot_x(np.deg2rad(rng.normal(3.7, 0.3)))
    return OrfdCalib(K, cam_RT, lidar_R, np.zeros(3))


def calib_text(calib: OrfdCalib) -> str:
    """The calib file text in the real syntax (space-separated, trailing space, no final newline)."""
    def line(key: str, values: np.ndarray) -> str:
        return f"{key}: " + "".join(f"{float(v)!r} " for v in np.ravel(values))
    return "\n".join([line("cam_K", calib.cam_K), line("cam_RT", calib.cam_RT), line("lidar_R", calib.lidar_R),
                      line("lidar_T", calib.lidar_T)])


def project_sparse(points_vehicle: np.ndarray, cam_RT: np.ndarray, K: np.ndarray, h: int, w: int) -> np.ndarray:
    """(H, W) float depth of vehicle-frame points (M, 3): nearest point per pixel, 0 = none."""
    pc = points_vehicle @ cam_RT[:3, :3].T + cam_RT[:3, 3]
    pc = pc[pc[:, 2] > 0.1]
    uvw = pc @ K.T
    col = np.round(uvw[:, 0] / uvw[:, 2]).astype(np.int64)
    row = np.round(uvw[:, 1] / uvw[:, 2]).astype(np.int64)
    ok = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    col, row, z = col[ok], row[ok], pc[ok, 2]
    order = np.argsort(-z)  # far first, so the nearest is written last
    depth = np.zeros((h, w))
    depth[row[order], col[order]] = z[order]
    return depth


def depth_u16(depth: np.ndarray, max_depth_m: float) -> np.ndarray:
    """Metres (H, W) -> uint16 v = round(256 z), 0 where no depth or beyond ``max_depth_m``."""
    ok = (depth > 0) & (depth <= min(max_depth_m, 65535 / 256))
    return np.where(ok, np.round(depth * 256.0), 0).astype(np.uint16)


def make_orfd_frame(cfg: OrfdSynthConfig, split: str, sequence: str, frame: int) -> dict:
    """Render one frame of a sequence; returns the arrays and texts to write."""
    seq_rng = frame_rng(cfg.seed, "orfd", f"{split}/{sequence}")
    scene, terrain = offroad_scene(seq_rng)
    K = scaled_K(BASE_K, cfg.width / BASE_WIDTH, cfg.height / BASE_HEIGHT)
    calib = orfd_calib(seq_rng, K)
    ts0 = 1623000000000 + int(seq_rng.integers(0, 900000000))
    rng = frame_rng(cfg.seed, "orfd", f"{split}/{sequence}/{frame}")
    hf = scene.objects[terrain]
    track = scene.meta["track"]
    x = 1.0 + frame * cfg.frame_step_m
    xs = np.array([x - 1.5, x, x + 1.5])
    yc = track_centre(track, xs)
    y = float(yc[1]) + rng.normal(0, 0.3)
    yaw = float(np.arctan2(yc[2] - yc[0], 3.0)) + rng.normal(0, np.deg2rad(2.0))
    zf, zb = height(hf, np.array([[x + 1.5, y], [x - 1.5, y]]))
    zl, zr = height(hf, np.array([[x, y + 0.8], [x, y - 0.8]]))
    R_wv = body_attitude(np.arctan2(zl - zr, 1.6), -np.arctan2(zf - zb, 3.0), yaw) @ WORLD_FROM_VEHICLE
    lidar_pos = np.array([x, y, float(height(hf, np.array([[x, y]]))[0]) + 1.9])
    R_cv, t_cv = calib.cam_RT[:3, :3], calib.cam_RT[:3, 3]
    R_cw = R_cv @ R_wv.T
    cam = Pinhole(K, cfg.width, cfg.height, R_cw, t_cv - R_cw @ lidar_pos)
    view = render_view(scene, cam, rng, shadows=cfg.shadows, haze_m=220.0, max_depth_m=150.0)
    gt = label_from_materials(view.material, {"dirt": ORFD_TRAVERSABLE}, ORFD_NON_TRAVERSABLE, ORFD_SKY)
    R_w_lidar = R_wv @ calib.lidar_R

    def reflectance(hits, points, dirs):
        cos = np.abs(np.einsum("ij,ij->i", hits.normal, dirs)) / np.linalg.norm(dirs, axis=1)
        return np.clip(REFLECTANCE[hits.material] * (0.4 + 0.6 * cos), 0, 1) * 255.0

    scan, ring = cfg.lidar().scan(scene, R_w_lidar, lidar_pos, rng, reflectance)
    lidar = np.concatenate([scan, ring[:, None].astype(np.float32)], axis=1).astype("<f4")
    pts_vehicle = scan[:, :3].astype(float) @ calib.lidar_R.T + calib.lidar_T
    sparse = project_sparse(pts_vehicle, calib.cam_RT, K, cfg.height, cfg.width)
    label = np.where(gt == ORFD_TRAVERSABLE, NAVIGABLE, NON_NAVIGABLE).astype(np.uint8)
    return {"ts": f"{ts0 + 100 * frame + int(rng.integers(0, 5)):013d}", "view": view, "gt": gt, "label": label,
            "lidar": lidar, "sparse": depth_u16(sparse, cfg.max_depth_m),
            "dense": depth_u16(view.depth, cfg.max_depth_m), "calib": calib_text(calib)}


def sequence_name(seed: int, split: str, k: int) -> str:
    """A real-looking sequence name ``y<MMDD>_<HHMM>``, unique within the split."""
    rng = frame_rng(seed, "orfd-name", f"{split}/{k}")
    return f"y{int(rng.integers(5, 8)):02d}{int(rng.integers(1, 29)):02d}_{(12 + k // 60) % 24:02d}{k % 60:02d}"


def _task(task: tuple) -> str:
    cfg, out, truth, split, sequence, frame = task
    f = make_orfd_frame(cfg, split, sequence, frame)
    root = out / split / sequence
    ts = f["ts"]
    write_png(root / IMAGE_DIR / f"{ts}.png", f["view"].rgb)
    write_png(root / DENSE_DIR / f"{ts}.png", f["dense"])
    write_png(root / SPARSE_DIR / f"{ts}.png", f["sparse"])
    write_bytes(root / LIDAR_DIR / f"{ts}.bin", f["lidar"].tobytes())
    write_text(root / CALIB_DIR / f"{ts}.txt", f["calib"])
    write_png(root / GT_DIR / f"{ts}{GT_SUFFIX}", f["gt"])
    if truth is not None:
        write_truth(truth, f"{split}/{sequence}/{ts}", f["view"], f["label"])
    return f"{split}/{sequence}/{ts}"


def synth_orfd(cfg: OrfdSynthConfig, out: str | Path, truth: str | Path | None = None,
               progress: bool = True) -> Summary:
    """Write a synthetic ORFD tree under ``out`` (and exact truth under ``truth``)."""
    out = Path(out)
    truth = Path(truth) if truth is not None else None
    elapsed = timer()
    tasks = []
    for split, n in zip(SPLITS, (cfg.frames, cfg.val_frames, cfg.test_frames), strict=True):
        for i in range(n):
            k = i // cfg.frames_per_sequence
            tasks.append((cfg, out, truth, split, sequence_name(cfg.seed, split, k), i % cfg.frames_per_sequence))
    frames = run_frames("orfd", tasks, _task, cfg.jobs, progress)
    if truth is not None:
        write_json(truth / "truth.json", {"dataset": "orfd", "config": saved_config(cfg), "frames": frames,
                                          "layout": TRUTH_LAYOUT})
    return Summary("orfd", len(frames), out, truth, elapsed())
