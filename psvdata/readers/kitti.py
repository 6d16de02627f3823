"""KITTI road reader (``data_road.zip`` + ``data_road_velodyne.zip`` merged into one tree).

Expected tree::

    <root>/training/image_2/<cat>_<idx>.png         RGB, size read from each image
    <root>/training/gt_image_2/<cat>_road_<idx>.png road GT (``<cat>_lane_<idx>.png`` is ignored)
    <root>/training/calib/<cat>_<idx>.txt           8 lines ``KEY: floats``
    <root>/training/velodyne/<cat>_<idx>.bin        float32 x, y, z, reflectance (velodyne frame)
    <root>/testing/{image_2,calib,velodyne}/...     no GT
    optional <root>/{training,testing}/depth_u16/<cat>_<idx>.png   uint16, metres = value / 1000

``<cat>`` is ``um``, ``umm`` or ``uu``; the category filter keeps the paper's ``um`` and ``umm`` by
default. Frames are listed once (sorted by name) and read lazily. Partners may differ per frame: a
training frame without its road GT (:attr:`KittiFrame.has_gt`), a frame with ``depth_u16`` but no
scan (:meth:`KittiFrame.depth_source`, ``auto``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psvdata.errors import DataError
from psvdata.io import read_bytes, read_png, read_png_u16
from psvdata.labels import KITTI_CATEGORIES, UnknownLabels, decode_kitti_road_gt
from psvdata.readers.base import (
    RawFrame,
    check_intrinsics,
    check_rotation,
    check_same_size,
    decode_gt,
    list_stems,
    read_calib_lines,
    require_dir,
)

SPLITS = ("training", "testing")
IMAGE_DIR = "image_2"
GT_DIR = "gt_image_2"
CALIB_DIR = "calib"
VELODYNE_DIR = "velodyne"
DEPTH_U16_DIR = "depth_u16"
IMAGE_SUFFIX = ".png"
CALIB_SUFFIX = ".txt"
VELODYNE_SUFFIX = ".bin"
DEPTH_U16_SCALE = 1000.0  # SNE-RoadSeg's depth_u16: metres = value / 1000
VELODYNE_FIELDS = 4  # x, y, z, reflectance as little-endian float32
DEPTH_SOURCES = ("velodyne", "depth_u16")  # what ``auto`` chooses between, per frame

CALIB_SHAPES = {
    "P0": (3, 4), "P1": (3, 4), "P2": (3, 4), "P3": (3, 4), "R0_rect": (3, 3),
    "Tr_velo_to_cam": (3, 4), "Tr_imu_to_velo": (3, 4), "Tr_cam_to_road": (3, 4),
}
ROAD_ONLY_KEYS = ("Tr_cam_to_road",)  # absent from object-benchmark calib files (7 lines)
ROTATION_KEYS = ("R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo", "Tr_cam_to_road")  # [R | t] or R

LAYOUT = "a KITTI road tree <root>/{training,testing}/{image_2,calib,velodyne,gt_image_2}"


@dataclass(frozen=True)
class KittiCalib:
    """Matrices of one KITTI calib file (float64). ``Tr_cam_to_road`` is None in object files."""

    P0: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    P3: np.ndarray
    R0_rect: np.ndarray
    Tr_velo_to_cam: np.ndarray
    Tr_imu_to_velo: np.ndarray
    Tr_cam_to_road: np.ndarray | None

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsics of image_2 (``P2[:, :3]``)."""
        return self.P2[:, :3].copy()

    def camera_height_pitch(self) -> tuple[float, float] | None:
        """(height in metres above the road plane, pitch in radians, positive = looking down).

        From ``Tr_cam_to_road`` = [R | t] (camera -> road coordinates; the road frame has y down like
        the camera and the road plane at y = 0): the camera centre sits at ``t`` in road coordinates,
        so its height is ``-t_y``; the optical axis in road coordinates is ``R[:, 2]``, so the pitch
        is ``asin(R[1, 2])``. None for object-benchmark files (no ``Tr_cam_to_road``).
        """
        if self.Tr_cam_to_road is None:
            return None
        R, t = self.Tr_cam_to_road[:, :3], self.Tr_cam_to_road[:, 3]
        return float(-t[1]), float(np.arcsin(np.clip(R[1, 2], -1.0, 1.0)))


def read_kitti_calib(path: str | Path, *, require_road: bool = False,
                     image_shape: tuple[int, ...] | None = None) -> KittiCalib:
    """Parse and validate a KITTI calib file (``KEY: floats`` per line; blank lines ignored).

    Every number must be finite; ``P0..P3`` must have positive focal lengths and last row (0, 0, 1, t);
    ``R0_rect`` and the rotation parts of the ``Tr_*`` must be rotations (orthonormal, det +1); with
    ``image_shape`` the principal point of ``P2`` must lie near the image's centre
    (:func:`~psvdata.readers.base.check_intrinsics`).

    Args:
        require_road: also require ``Tr_cam_to_road`` (road-benchmark files have 8 keys; object-benchmark
            files have the first 7 and are accepted when False).
        image_shape: (H, W, ...) of image_2, when known.
    Raises:
        DataError: a missing key (naming file and key), a line that does not parse, a wrong count, or a
            value that fails the checks above.
    """
    flat = read_calib_lines(path, "a KITTI calib file", {k: r * c for k, (r, c) in CALIB_SHAPES.items()})
    values = {k: v.reshape(CALIB_SHAPES[k]) for k, v in flat.items()}
    required = [k for k in CALIB_SHAPES if require_road or k not in ROAD_ONLY_KEYS]
    missing = [k for k in required if k not in values]
    if missing:
        raise DataError(path, f"calib keys {required}", f"missing key {missing[0]}" + (
            f" (and {missing[1:]})" if len(missing) > 1 else ""), "the calib file is truncated or of another format")
    path = Path(path)
    for key in ("P0", "P1", "P2", "P3"):
        check_intrinsics(path, values[key][:, :3], image_shape if key == "P2" else None, key=key)
    for key in ROTATION_KEYS:
        if key in values:
            check_rotation(path, key, values[key][:, :3])
    return KittiCalib(**{k: values.get(k) for k in CALIB_SHAPES})


def read_velodyne(path: str | Path) -> np.ndarray:
    """Velodyne ``.bin`` -> (N, 4) float32 (x forward, y left, z up in metres; reflectance).

    Raises:
        DataError: missing file, a size that is not a multiple of 16 bytes, an empty scan or
            non-finite coordinates.
    """
    path = Path(path)
    data = read_bytes(path, "a velodyne scan (.bin)")
    size = len(data)
    record = 4 * VELODYNE_FIELDS
    if size % record:
        raise DataError(path, f"a size that is a multiple of {record} bytes (float32 x, y, z, reflectance)",
                        f"{size} bytes", "the scan is truncated or not a KITTI velodyne file")
    if size == 0:
        raise DataError(path, "a scan with at least one point", "an empty file (0 bytes)")
    points = np.frombuffer(data, dtype="<f4").reshape(-1, VELODYNE_FIELDS).copy()
    if not np.isfinite(points[:, :3]).all():
        raise DataError(path, "finite point coordinates", f"{int((~np.isfinite(points[:, :3])).any(1).sum())} "
                        "points with NaN or infinite coordinates")
    return points


def road_gt_name(stem: str) -> str:
    """The road GT file name of frame ``<cat>_<idx>``: ``<cat>_road_<idx>.png``."""
    cat, _, idx = stem.partition("_")
    return f"{cat}_road_{idx}{IMAGE_SUFFIX}"


def _present(path: Path) -> bool:
    return path.exists() or path.is_symlink()


def depth_source_of(src_depth: str | Path) -> str:
    """``velodyne`` or ``depth_u16``: the source of a converted frame from its ``src_depth`` path."""
    by_folder = {VELODYNE_DIR: "velodyne", DEPTH_U16_DIR: "depth_u16"}
    folder = Path(src_depth).parent.name
    if folder not in by_folder:
        raise ValueError(f"a KITTI depth path lies in one of {sorted(by_folder)}, got {src_depth!r}")
    return by_folder[folder]


@dataclass(frozen=True)
class KittiFrame(RawFrame):
    """One KITTI road frame (``frame`` = ``<cat>_<idx>``, ``category`` = ``<cat>``)."""

    calib_path: Path
    velodyne_path: Path
    gt_path: Path | None
    depth_u16_path: Path

    def partners(self) -> dict[str, Path | None]:
        return {"calib": self.calib_path, "velodyne": self.velodyne_path, "gt": self.gt_path,
                "depth_u16": self.depth_u16_path}

    @property
    def has_gt(self) -> bool:
        """True when the frame's road GT file is there (a broken link counts: reading it names the error)."""
        return self.gt_path is not None and _present(self.gt_path)

    def depth_source(self, wanted: str) -> str:
        """The depth source of this frame: ``wanted``, or for ``auto`` ``velodyne`` where the frame's scan is
        there (a broken link counts) and ``depth_u16`` otherwise."""
        if wanted != "auto":
            return wanted
        return "velodyne" if _present(self.velodyne_path) else "depth_u16"

    def calib(self, image_shape: tuple[int, ...] | None = None) -> KittiCalib:
        """All matrices (road files: 8 keys required), validated against the image size when given."""
        return read_kitti_calib(self.calib_path, require_road=True, image_shape=image_shape)

    def scan(self) -> np.ndarray:
        """(N, 4) float32 velodyne points."""
        return read_velodyne(self.velodyne_path)

    def depth_u16(self) -> np.ndarray:
        """(H, W) float32 metres from ``depth_u16`` (value / 1000; 0 = none)."""
        return read_png_u16(self.depth_u16_path).astype(np.float32) / np.float32(DEPTH_U16_SCALE)

    def label(self, image_shape: tuple[int, ...] | None = None, *, unknown: UnknownLabels = "error") -> np.ndarray:
        """(H, W) uint8 road label 1 / 0 / 255; checks the size against ``image_shape`` when given.

        ``unknown``: a colour outside the KITTI table is an error, or (``ignore``) 255."""
        if self.gt_path is None:
            raise DataError(self.image_path, "a frame with road GT", f"split {self.split} has no GT")
        gt = read_png(self.gt_path, mode="rgb")
        if image_shape is not None:
            check_same_size(self.gt_path, gt.shape, image_shape, "road GT")
        return decode_gt(self.gt_path, decode_kitti_road_gt, gt, unknown=unknown)


class KittiRoad:
    """KITTI road reader.

    Args:
        root: the tree described in the module docstring.
        categories: categories kept (default um and umm, the paper's); None keeps all three.
    Raises:
        DataError: a missing root, or a root with neither ``training/image_2`` nor ``testing/image_2``.
    """

    name = "kitti"
    splits = SPLITS

    def __init__(self, root: str | Path, categories: tuple[str, ...] | None = ("um", "umm")) -> None:
        self.root = require_dir(Path(root), LAYOUT)
        cats = tuple(KITTI_CATEGORIES if categories is None else categories)
        unknown = [c for c in cats if c not in KITTI_CATEGORIES]
        if unknown:
            raise DataError(self.root, f"categories among {list(KITTI_CATEGORIES)}", f"{unknown}")
        self.categories = cats
        if not any((self.root / s / IMAGE_DIR).is_dir() for s in SPLITS):
            found = sorted(p.name for p in self.root.iterdir())[:10]
            raise DataError(self.root, LAYOUT, f"entries {found}", "point --root at the folder holding training/")

    def frames(self, split: str = "training") -> list[KittiFrame]:
        """Frames of ``split`` in the kept categories, sorted by name ([] when the split is absent)."""
        if split not in SPLITS:
            raise ValueError(f"KITTI split must be one of {SPLITS}, got {split!r}")
        base = self.root / split
        out = []
        for stem in list_stems(base / IMAGE_DIR, IMAGE_SUFFIX):
            cat, _, idx = stem.partition("_")
            if cat not in self.categories or not idx:
                continue
            out.append(KittiFrame(
                frame=stem, split=split, category=cat, sequence="", image_path=base / IMAGE_DIR / f"{stem}.png",
                calib_path=base / CALIB_DIR / f"{stem}{CALIB_SUFFIX}",
                velodyne_path=base / VELODYNE_DIR / f"{stem}{VELODYNE_SUFFIX}",
                gt_path=base / GT_DIR / road_gt_name(stem) if split == "training" else None,
                depth_u16_path=base / DEPTH_U16_DIR / f"{stem}.png",
            ))
        return out

    def orphans(self, split: str = "training") -> list[Path]:
        """Partner files (calib, scan, road GT) of the kept categories that have no image."""
        base = self.root / split
        images = {f.frame for f in self.frames(split)}
        out = []
        for folder, suffix in ((CALIB_DIR, CALIB_SUFFIX), (VELODYNE_DIR, VELODYNE_SUFFIX), (DEPTH_U16_DIR, ".png")):
            for stem in list_stems(base / folder, suffix):
                if stem.partition("_")[0] in self.categories and stem not in images:
                    out.append(base / folder / f"{stem}{suffix}")
        for stem in list_stems(base / GT_DIR, ".png"):
            cat, _, rest = stem.partition("_")
            kind, _, idx = rest.partition("_")
            if kind == "road" and cat in self.categories and f"{cat}_{idx}" not in images:
                out.append(base / GT_DIR / f"{stem}.png")
        return sorted(out)
