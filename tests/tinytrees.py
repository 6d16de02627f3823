"""Tiny raw datasets in the real on-disk layouts, for tests (a few small frames in ``tmp_path``).

Each ``write_tiny_<dataset>(root, ...) -> Path`` writes a tree that the matching reader in
``psvdata.readers`` expects and returns ``root``. Scenes are simple and geometric (a ground plane
seen from a camera at driving height, a fronto-parallel wall beyond it), so the depth is finite
everywhere and conversion produces meaningful normals; images are seeded noise over a sky/ground
split. Everything is deterministic for a seed. Defaults keep images small (tens of pixels high).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

# The real KITTI road calibration of um_000000 (only the image size is rescaled by the writers).
KITTI_CALIB = {
    "P0": [721.5377, 0, 609.5593, 0, 0, 721.5377, 172.854, 0, 0, 0, 1, 0],
    "P1": [721.5377, 0, 609.5593, -387.5744, 0, 721.5377, 172.854, 0, 0, 0, 1, 0],
    "P2": [721.5377, 0, 609.5593, 44.85728, 0, 721.5377, 172.854, 0.2163791, 0, 0, 1, 0.002745884],
    "P3": [721.5377, 0, 609.5593, -339.5242, 0, 721.5377, 172.854, 2.199936, 0, 0, 1, 0.002729905],
    "R0_rect": [0.9999239, 0.00983776, -0.007445048, -0.009869795, 0.9999421, -0.004278459, 0.007402527,
                0.004351614, 0.9999631],
    "Tr_velo_to_cam": [0.007533745, -0.9999714, -0.000616602, -0.004069766, 0.01480249, 0.0007280733, -0.9998902,
                       -0.07631618, 0.9998621, 0.00752379, 0.01480755, -0.2717806],
    "Tr_imu_to_velo": [0.9999976, 0.0007553071, -0.002035826, -0.8086759, -0.0007854027, 0.9998898, -0.01482298,
                       0.3195559, 0.002024406, 0.01482454, 0.9998881, -0.7997231],
    "Tr_cam_to_road": [0.9999570839814, -0.005508724949246, -0.007452906591504, 0.009610489538319,
                       0.005425697507328, 0.9999234779341, -0.01111504746388, -1.59713440191,
                       0.007513565886504, 0.01107413060494, 0.9999104059534, 0.278860629806],
}
KITTI_FULL_SIZE = (375, 1242)
VELODYNE_HEIGHT = 1.73  # metres above the road


def _write_png(path: Path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def _noise_image(rng: np.random.Generator, size: tuple[int, int], horizon: int) -> np.ndarray:
    h, w = size
    image = rng.integers(0, 40, (h, w, 3), dtype=np.uint8)
    image[:horizon] += np.array([110, 140, 200], np.uint8)  # sky
    image[horizon:] += np.array([90, 90, 90], np.uint8)  # road
    return image


def plane_wall_depth(size: tuple[int, int], fy: float, cy: float, height: float, wall: float) -> np.ndarray:
    """(H, W) float32 Z-depth of a ground plane ``height`` metres below the camera (y down) in front of a
    fronto-parallel wall at Z = ``wall``: ``Z = min(height * fy / (v - cy), wall)``."""
    h, w = size
    v = np.arange(h, dtype=np.float64)[:, None] - cy
    with np.errstate(divide="ignore"):
        ground = np.where(v > 0, height * fy / np.maximum(v, 1e-9), np.inf)
    return np.broadcast_to(np.minimum(ground, wall), (h, w)).astype(np.float32)


def kitti_calib_text(size: tuple[int, int] = KITTI_FULL_SIZE, *, road: bool = True) -> str:
    """A KITTI calib file in the real text format, the projections scaled to image ``size`` (H, W): focal
    lengths and ``cx`` (and the P translations) by W / 1242, ``cy`` by H / 375."""
    s, sy = size[1] / KITTI_FULL_SIZE[1], size[0] / KITTI_FULL_SIZE[0]
    lines = []
    for key, values in KITTI_CALIB.items():
        if key == "Tr_cam_to_road" and not road:
            continue
        v = np.array(values, dtype=np.float64)
        if key.startswith("P"):
            v = v.reshape(3, 4) * np.array([[s], [s], [1.0]])  # square pixels: one focal scale
            v[1, 2] = v[1, 2] / s * sy  # the principal row follows the image height
            v = v.ravel()
        lines.append(f"{key}: " + " ".join(f"{x:.12e}" for x in v))
    return "\n".join(lines) + "\n"


def kitti_scan(rng: np.random.Generator, n: int = 3000, *, wall: float = 30.0) -> np.ndarray:
    """(n, 4) float32 velodyne points: road z = -1.73 m ahead, a wall at x = ``wall``, a quarter behind."""
    n_ground, n_wall, n_back = n // 2, n // 4, n - n // 2 - n // 4
    ground = np.column_stack([rng.uniform(4, wall - 1, n_ground), rng.uniform(-12, 12, n_ground),
                              np.full(n_ground, -VELODYNE_HEIGHT)])
    wall_pts = np.column_stack([np.full(n_wall, wall), rng.uniform(-12, 12, n_wall),
                                rng.uniform(-VELODYNE_HEIGHT, 1.0, n_wall)])
    back = np.column_stack([rng.uniform(-30, -3, n_back), rng.uniform(-12, 12, n_back),
                            np.full(n_back, -VELODYNE_HEIGHT)])
    xyz = np.vstack([ground, wall_pts, back])
    return np.column_stack([xyz, rng.uniform(0, 1, len(xyz))]).astype("<f4")


def kitti_gt(size: tuple[int, int], horizon: int) -> np.ndarray:
    """(H, W, 3) RGB road GT: black above ``horizon``, magenta lower-middle trapezoid, red elsewhere."""
    h, w = size
    gt = np.zeros((h, w, 3), np.uint8)
    gt[horizon:] = (255, 0, 0)
    rows = np.arange(horizon, h)
    half = 0.1 * w + 0.35 * w * (rows - horizon) / max(h - horizon, 1)
    cols = np.arange(w)
    road = np.abs(cols[None, :] - w / 2) < half[:, None]
    gt[horizon:][road] = (255, 0, 255)
    return gt


def write_tiny_kitti(root: str | Path, n_per_cat: int = 2, size: tuple[int, int] = (64, 200), *,
                     categories: tuple[str, ...] = ("um", "umm"), n_testing: int = 1, depth_u16: bool = False,
                     seed: int = 0) -> Path:
    """A KITTI road tree: training (image_2, gt_image_2 road + um lane, calib, velodyne) and testing.

    Args:
        n_per_cat: training frames per category (``<cat>_000000`` ...); testing has ``n_testing`` per category.
        size: image (H, W); P0..P3 are rescaled from the real calib accordingly.
        depth_u16: also write ``depth_u16`` (metres * 1000) of the plane + wall scene.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    calib = kitti_calib_text(size)
    fy = KITTI_CALIB["P2"][5] * size[1] / KITTI_FULL_SIZE[1]
    cy = KITTI_CALIB["P2"][6] * size[0] / KITTI_FULL_SIZE[0]
    horizon = int(round(cy))
    for split, count in (("training", n_per_cat), ("testing", n_testing)):
        base = root / split
        for cat in categories:
            for i in range(count):
                stem = f"{cat}_{i:06d}"
                _write_png(base / "image_2" / f"{stem}.png", _noise_image(rng, size, horizon))
                (base / "calib").mkdir(parents=True, exist_ok=True)
                (base / "calib" / f"{stem}.txt").write_text(calib)
                (base / "velodyne").mkdir(parents=True, exist_ok=True)
                kitti_scan(rng).tofile(base / "velodyne" / f"{stem}.bin")
                if depth_u16:
                    depth = plane_wall_depth(size, fy, cy, 1.65, 30.0)
                    _write_png(base / "depth_u16" / f"{stem}.png", np.round(depth * 1000).astype(np.uint16))
                if split == "training":
                    gt = kitti_gt(size, horizon + i)
                    _write_png(base / "gt_image_2" / f"{cat}_road_{i:06d}.png", gt)
                    if cat == "um":
                        _write_png(base / "gt_image_2" / f"{cat}_lane_{i:06d}.png", gt[..., ::-1].copy())
    return root


def write_tiny_cityscapes(root: str | Path, cities: tuple[str, ...] = ("aachen", "bochum"), n_per_city: int = 1,
                          size: tuple[int, int] = (64, 128), *, splits: tuple[str, ...] = ("train", "val"),
                          seed: int = 0) -> Path:
    """A Cityscapes tree: leftImg8bit, disparity (p = 256 d + 1), camera json, gtFine labelIds.

    Each city has its own calibration (fx differs by city). Labels: road (7) lower middle, sidewalk (8)
    at the sides, building (11) on the wall, sky (23) above, ego vehicle (1) on the bottom row.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    h, w = size
    for split in splits:
        for c, city in enumerate(cities):
            fx = 2262.52 * w / 2048 * (1 + 0.01 * c)
            cam = {"extrinsic": {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0, "yaw": -0.0195,
                                 "x": 1.7, "y": 0.1, "z": 1.22},
                   "intrinsic": {"fx": fx, "fy": fx, "u0": w / 2, "v0": h / 2}}
            for i in range(n_per_city):
                stem = f"{city}_{i:06d}_{19 + i:06d}"
                sub = Path(split) / city
                _write_png(root / "leftImg8bit" / sub / f"{stem}_leftImg8bit.png", _noise_image(rng, size, h // 2))
                depth = plane_wall_depth(size, fx, h / 2, 1.22, 40.0)
                disp = 0.209313 * fx / depth
                p = np.round(disp * 256 + 1).astype(np.uint16)
                p[:2] = 0  # invalid rows at the top
                _write_png(root / "disparity" / sub / f"{stem}_disparity.png", p)
                (root / "camera" / sub).mkdir(parents=True, exist_ok=True)
                (root / "camera" / sub / f"{stem}_camera.json").write_text(json.dumps(cam, indent=2))
                ids = np.full(size, 23, np.uint8)
                ids[h // 2 - h // 8: h // 2] = 11
                ids[h // 2:] = 8
                ids[h // 2:, w // 4: 3 * w // 4] = 7
                ids[-1] = 1
                _write_png(root / "gtFine" / sub / f"{stem}_gtFine_labelIds.png", ids)
    return root


ORFD_CALIB_TEMPLATE = (
    "cam_K: {fx} 0.0 {cx} 0.0 {fy} {cy} 0.0 0.0 1.0 \n"
    "cam_RT: 0.9990242442017794 -0.03870134489718302 -0.02127828471028577 0.0019129833672195673 "
    "-0.025608957095939373 -0.1150890189011354 -0.9930250243799661 0.1408030241727829 0.03598250704885683 "
    "0.9926009891348704 -0.11596782120465826 0.08308956027030945 0.0 0.0 0.0 1.0 \n"
    "lidar_R: -0.996479 -0.0834525 0.00805512 0.0837999 -0.994374 0.0647862 0.00260323 0.0652331 0.997867 \n"
    "lidar_T: 0 0 0 "
)


def write_tiny_orfd(root: str | Path, sequences: dict[str, tuple[str, ...]] | None = None, n_per_seq: int = 2,
                    size: tuple[int, int] = (72, 128), *, seed: int = 0) -> Path:
    """An ORFD tree: per sequence image_data, dense_depth, sparse_depth, lidar_data, calib, gt_image.

    Args:
        sequences: split -> sequence names (default one sequence in each of training/validation/testing).
        size: image (H, W); ``cam_K`` is the real one scaled to it. Timestamps are 13-digit, 100 ms apart.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    sequences = sequences or {"training": ("x0613_1001",), "validation": ("y0616_1002",), "testing": ("c2021_1003",)}
    h, w = size
    fx, fy = 1487.752825 * w / 1280, 1471.063437 * h / 720
    cx, cy = 625.011716 * w / 1280, 376.483801 * h / 720
    ts0 = 1623721491895
    for split, seqs in sequences.items():
        for s, seq in enumerate(seqs):
            base = root / split / seq
            for i in range(n_per_seq):
                ts = str(ts0 + 100_000 * s + 100 * i)
                _write_png(base / "image_data" / f"{ts}.png", _noise_image(rng, size, int(cy)))
                depth = plane_wall_depth(size, fy, cy, 1.5, 25.0)
                _write_png(base / "dense_depth" / f"{ts}.png", np.round(depth * 256).astype(np.uint16))
                sparse = np.where(rng.random(size) < 0.05, depth, 0)
                _write_png(base / "sparse_depth" / f"{ts}.png", np.round(sparse * 256).astype(np.uint16))
                (base / "lidar_data").mkdir(parents=True, exist_ok=True)
                rng.uniform(-20, 20, (500, 5)).astype("<f4").tofile(base / "lidar_data" / f"{ts}.bin")
                (base / "calib").mkdir(parents=True, exist_ok=True)
                (base / "calib" / f"{ts}.txt").write_text(ORFD_CALIB_TEMPLATE.format(fx=fx, fy=fy, cx=cx, cy=cy))
                gt = np.zeros(size, np.uint8)
                gt[: int(cy)] = 128
                gt[int(cy) + 2:, w // 4: 3 * w // 4] = 255
                _write_png(base / "gt_image" / f"{ts}_fillcolor.png", gt)
    return root


def write_tiny_indoor(root: str | Path, sequences: tuple[str, ...] = ("office", "lab"), n_per_seq: int = 2,
                      size: tuple[int, int] = (48, 64), *, seed: int = 0, with_pose: bool = True) -> Path:
    """An INDOOR tree: per sequence rgb/, depth/ (uint16 mm) of a floor + wall, and camera.json.

    Args:
        with_pose: add the optional ``camera_height_m`` / ``camera_pitch_rad`` to camera.json.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    h, w = size
    cam = {"fx": 0.9 * w, "fy": 0.9 * w, "cx": w / 2 - 0.5, "cy": h / 2 - 0.5, "depth_scale": 1000.0}
    if with_pose:
        cam |= {"camera_height_m": 0.8, "camera_pitch_rad": 0.0}
    for seq in sequences:
        base = root / seq
        base.mkdir(parents=True, exist_ok=True)
        (base / "camera.json").write_text(json.dumps(cam, indent=2))
        for i in range(n_per_seq):
            stem = f"{i:06d}"
            _write_png(base / "rgb" / f"{stem}.png", _noise_image(rng, size, h // 2))
            depth = plane_wall_depth(size, cam["fy"], cam["cy"], 0.8, 5.0)
            _write_png(base / "depth" / f"{stem}.png", np.round(depth * 1000).astype(np.uint16))
    return root
