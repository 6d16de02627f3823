"""Synthetic KITTI road: ``image_2``, ``calib``, ``velodyne`` and ``gt_image_2`` in the real format.

Raw tree written under ``out`` (data-spec section 1)::

    training/image_2/<cat>_<idx>.png          RGB, width x height (default 1242 x 375)
    training/gt_image_2/<cat>_road_<idx>.png  magenta road / red valid non-road / black not evaluated
    training/calib/<cat>_<idx>.txt            8 lines P0..P3, R0_rect, Tr_velo_to_cam, Tr_imu_to_velo,
                                              Tr_cam_to_road (%.12e, as in the real files)
    training/velodyne/<cat>_<idx>.bin         float32 x, y, z, reflectance (velodyne frame)
    testing/{image_2,calib,velodyne}/...      the same without GT

Decisions:
- Calibration: the published KITTI road calibration (fx = fy = 721.5377, cx = 609.5593,
  cy = 172.854, the real ``Tr_velo_to_cam`` axis permutation, ``R0_rect``); the velodyne is 1.73 m
  above the road (camera about 1.65 m). Per frame the vehicle's pose on the road varies (yaw, lateral
  offset, pitch, roll, height), which shows in ``Tr_cam_to_road`` (cam0 -> road frame: x right, y down,
  z forward, origin on the road below cam0, road plane y = 0).
- Smaller images (tests, demo) scale P0..P3 by (width / 1242, height / 375) about pixel centres.
- GT black (not evaluated): ground surfaces (road, sidewalk, curb, grass) farther than
  ``eval_max_depth_m`` (46 m, the end of the benchmark's bird's-eye-view range); sky is red as in
  the real GT.
- LiDAR: 64 beams evenly from +2 to -24.9 degrees, 0.17 degree azimuth step (2118 columns, about
  120 k returns), range noise sigma 2 cm, 8 % dropouts, 1-120 m; reflectance from the material
  (lane marks bright) times the incidence cosine.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psvdata.errors import ConfigError
from psvdata.io import write_bytes, write_json, write_png, write_text
from psvdata.labels import IGNORE, KITTI_CATEGORIES, NAVIGABLE, NON_NAVIGABLE
from psvdata.readers.kitti import (
    CALIB_DIR,
    CALIB_SHAPES,
    CALIB_SUFFIX,
    GT_DIR,
    IMAGE_DIR,
    IMAGE_SUFFIX,
    SPLITS,
    VELODYNE_DIR,
    VELODYNE_SUFFIX,
    KittiCalib,
    road_gt_name,
)
from psvdata.synth.camera import Pinhole, SpinningLidar, body_attitude
from psvdata.synth.raycast import Hits
from psvdata.synth.render import (
    TRUTH_LAYOUT,
    Summary,
    View,
    frame_rng,
    label_from_materials,
    render_view,
    run_frames,
    saved_config,
    timer,
    write_truth,
)
from psvdata.synth.shading import MATERIAL_ID, REFLECTANCE, lane_mark_mask
from psvdata.synth.urban import street_scene

BASE_WIDTH, BASE_HEIGHT = 1242, 375
P0 = np.array([[721.5377, 0.0, 609.5593, 0.0], [0.0, 721.5377, 172.854, 0.0], [0.0, 0.0, 1.0, 0.0]])
P1 = P0 + np.array([[0.0, 0.0, 0.0, -387.5744], [0.0] * 4, [0.0] * 4])
P2 = P0 + np.array([[0.0, 0.0, 0.0, 44.85728], [0.0, 0.0, 0.0, 0.2163791], [0.0, 0.0, 0.0, 0.002745884]])
P3 = P0 + np.array([[0.0, 0.0, 0.0, -339.5242], [0.0, 0.0, 0.0, 2.199936], [0.0, 0.0, 0.0, 0.002729905]])
R0_RECT = np.array([[0.9999239, 0.00983776, -0.007445048], [-0.009869795, 0.9999421, -0.004278459],
                    [0.007402527, 0.004351614, 0.9999631]])
TR_VELO_TO_CAM = np.array([[0.007533745, -0.9999714, -0.000616602, -0.004069766],
                           [0.01480249, 0.0007280733, -0.9998902, -0.07631618],
                           [0.9998621, 0.00752379, 0.01480755, -0.2717806]])
TR_IMU_TO_VELO = np.array([[0.9999976, 0.0007553071, -0.002035826, -0.8086759],
                           [-0.0007854027, 0.9998898, -0.01482298, 0.3195559],
                           [0.002024406, 0.01482454, 0.9998881, -0.7997231]])
VELO_HEIGHT_M = 1.73
GROUND = ("road", "sidewalk", "curb", "grass")
TRAINING = SPLITS[0]  # the split with road GT


@dataclass(frozen=True)
class KittiSynthConfig:
    """``psvdata synth kitti`` parameters (params.yaml ``synth.kitti``); demo-sized defaults.

    ``frames`` / ``test_frames``: frames per category in training / testing.
    """

    frames: int = 40
    test_frames: int = 1
    categories: tuple[str, ...] = KITTI_CATEGORIES
    width: int = BASE_WIDTH
    height: int = BASE_HEIGHT
    seed: int = 0
    jobs: int = 1
    shadows: bool = True
    eval_max_depth_m: float = 46.0
    lidar_beams: int = 64
    lidar_elev_max_deg: float = 2.0
    lidar_elev_min_deg: float = -24.9
    lidar_az_step_deg: float = 0.17
    lidar_sigma_m: float = 0.02
    lidar_dropout: float = 0.08
    lidar_max_range_m: float = 120.0

    def __post_init__(self) -> None:
        bad = sorted(set(self.categories) - set(KITTI_CATEGORIES))
        if bad or not self.categories:
            raise ConfigError(f"synth.kitti.categories: expected a non-empty subset of {KITTI_CATEGORIES}, got {bad}")
        if self.frames < 0 or self.test_frames < 0 or self.width < 16 or self.height < 16:
            raise ConfigError(f"synth.kitti: frames >= 0 and an image of at least 16x16 expected, got {self}")

    def lidar(self) -> SpinningLidar:
        """The simulated scanner."""
        return SpinningLidar(self.lidar_beams, self.lidar_elev_max_deg, self.lidar_elev_min_deg,
                             self.lidar_az_step_deg, self.lidar_sigma_m, self.lidar_dropout, 1.0,
                             self.lidar_max_range_m)


def calib_text(calib: KittiCalib) -> str:
    """The 8-line calib file text in the real format (the reader's key order, ``%.12e``)."""
    return "".join(f"{k}: " + " ".join(f"{v:.12e}" for v in np.ravel(getattr(calib, k))) + "\n"
                   for k in CALIB_SHAPES)


def _pixel_scale(width: int, height: int) -> np.ndarray:
    sx, sy = width / BASE_WIDTH, height / BASE_HEIGHT
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.concatenate([R, np.asarray(t).reshape(3, 1)], axis=1)


def kitti_sensors(rng: np.random.Generator, width: int, height: int, ego_y: float
                  ) -> tuple[Pinhole, np.ndarray, np.ndarray, KittiCalib]:
    """Random vehicle pose on the road -> (image_2 camera, world-from-velodyne R, velodyne position, calib)."""
    R_wv = body_attitude(rng.normal(0.0, np.deg2rad(0.3)), rng.normal(0.0, np.deg2rad(0.5)),
                         float(np.clip(rng.normal(0.0, np.deg2rad(1.5)), -0.06, 0.06)))
    p_v = np.array([0.0, ego_y + rng.normal(0.0, 0.2), 0.0]) + R_wv @ np.array([0.0, 0.0, VELO_HEIGHT_M])
    p_v[2] += rng.normal(0.0, 0.01)
    S = _pixel_scale(width, height)
    Ps = tuple(S @ p for p in (P0, P1, P2, P3))
    K = Ps[2][:, :3]
    t_prime = np.linalg.solve(K, Ps[2][:, 3])
    R_tr, t_tr = TR_VELO_TO_CAM[:, :3], TR_VELO_TO_CAM[:, 3]
    R_c2w = R0_RECT @ R_tr @ R_wv.T
    t_c2 = R0_RECT @ t_tr + t_prime - R_c2w @ p_v
    cam = Pinhole(K, width, height, R_c2w, t_c2)
    # cam0 (unrectified) pose, then the road frame below it (x right, y down, z forward).
    R_c0w = R_tr @ R_wv.T
    c0 = -R_c0w.T @ (t_tr - R_c0w @ p_v)
    fwd = R_c0w.T[:, 2].copy()
    fwd[2] = 0.0
    z_k = fwd / np.linalg.norm(fwd)
    y_k = np.array([0.0, 0.0, -1.0])
    R_kw = np.stack([np.cross(y_k, z_k), y_k, z_k])
    origin = np.array([c0[0], c0[1], 0.0])
    R_kc0 = R_kw @ R_c0w.T
    t_kc0 = R_kw @ (c0 - origin)
    calib = KittiCalib(*Ps, R0_rect=R0_RECT, Tr_velo_to_cam=TR_VELO_TO_CAM, Tr_imu_to_velo=TR_IMU_TO_VELO,
                       Tr_cam_to_road=_rigid(R_kc0, t_kc0))
    return cam, R_wv, p_v, calib


def lidar_reflectance(marks: list[tuple[float, float, bool]]):
    """Reflectance callable for ``SpinningLidar.scan``: material reflectance x incidence, bright marks."""
    def reflectance(hits: Hits, points: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        cos = np.abs(np.einsum("ij,ij->i", hits.normal, dirs)) / np.linalg.norm(dirs, axis=1)
        r = REFLECTANCE[hits.material] * (0.4 + 0.6 * cos)
        on_road = hits.material == MATERIAL_ID["road"]
        r[on_road & lane_mark_mask(points, marks)] = 0.85
        return np.clip(r, 0.0, 1.0)
    return reflectance


@dataclass(frozen=True)
class SynthKittiFrame:
    """Everything one synthetic KITTI frame consists of (before writing): the rendered view, GT colours,
    truth label, calibration and scan (the reader's :class:`~psvdata.readers.kitti.KittiFrame` is where such
    a frame's files are)."""

    name: str
    view: View
    gt_rgb: np.ndarray
    label: np.ndarray
    calib: KittiCalib
    scan: np.ndarray


def make_kitti_frame(cfg: KittiSynthConfig, split: str, category: str, index: int) -> SynthKittiFrame:
    """Render one frame (deterministic in (seed, split, category, index))."""
    name = f"{category}_{index:06d}"
    rng = frame_rng(cfg.seed, "kitti", f"{split}/{name}")
    scene, street = street_scene(rng, category)
    cam, R_wv, p_v, calib = kitti_sensors(rng, cfg.width, cfg.height, street.ego_y)
    view = render_view(scene, cam, rng, shadows=cfg.shadows)
    road = label_from_materials(view.material, {"road": 1}, 0, 0).astype(bool)
    ground = np.isin(view.material, [MATERIAL_ID[m] for m in GROUND])
    excluded = ground & (view.depth > cfg.eval_max_depth_m)
    label = np.where(road, NAVIGABLE, NON_NAVIGABLE).astype(np.uint8)
    label[excluded] = IGNORE
    gt = np.zeros((*label.shape, 3), np.uint8)
    gt[label != IGNORE] = (255, 0, 0)
    gt[label == NAVIGABLE] = (255, 0, 255)
    scan, _ = cfg.lidar().scan(scene, R_wv, p_v, rng, lidar_reflectance(scene.meta["marks"]))
    return SynthKittiFrame(name, view, gt, label, calib, scan)


def write_kitti_frame(frame: SynthKittiFrame, out: Path, truth: Path | None, split: str) -> None:
    """Write one frame in the raw layout of :mod:`psvdata.readers.kitti` (and its truth)."""
    root = out / split
    write_png(root / IMAGE_DIR / f"{frame.name}{IMAGE_SUFFIX}", frame.view.rgb)
    write_text(root / CALIB_DIR / f"{frame.name}{CALIB_SUFFIX}", calib_text(frame.calib))
    write_bytes(root / VELODYNE_DIR / f"{frame.name}{VELODYNE_SUFFIX}", frame.scan.astype("<f4").tobytes())
    if split == TRAINING:
        write_png(root / GT_DIR / road_gt_name(frame.name), frame.gt_rgb)
    if truth is not None:
        write_truth(truth, f"{split}/{frame.name}", frame.view, frame.label)


def _kitti_task(task: tuple) -> str:
    cfg, out, truth, split, category, index = task
    frame = make_kitti_frame(cfg, split, category, index)
    write_kitti_frame(frame, out, truth, split)
    return f"{split}/{frame.name}"


def synth_kitti(cfg: KittiSynthConfig, out: str | Path, truth: str | Path | None = None,
                progress: bool = True) -> Summary:
    """Write a synthetic KITTI road tree under ``out`` (and exact truth under ``truth``)."""
    out = Path(out)
    truth = Path(truth) if truth is not None else None
    elapsed = timer()
    tasks = [(cfg, out, truth, split, cat, i)
             for split, n in zip(SPLITS, (cfg.frames, cfg.test_frames), strict=True)
             for cat in cfg.categories for i in range(n)]
    frames = run_frames("kitti", tasks, _kitti_task, cfg.jobs, progress)
    if truth is not None:
        write_json(truth / "truth.json", {"dataset": "kitti", "config": saved_config(cfg), "frames": frames,
                                          "layout": TRUTH_LAYOUT})
    return Summary("kitti", len(frames), out, truth, elapsed())

