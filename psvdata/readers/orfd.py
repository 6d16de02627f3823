"""ORFD (off-road freespace detection) reader.

Expected tree::

    <root>/{training,validation,testing}/<sequence>/image_data/<ts>.png          RGB (1280x720)
                                                   /dense_depth/<ts>.png         uint16, metres = v / 256
                                                   /sparse_depth/<ts>.png        same, projected LiDAR
                                                   /lidar_data/<ts>.bin          float32, 5 values per point
                                                   /calib/<ts>.txt               cam_K, cam_RT, lidar_R, lidar_T
                                                   /gt_image/<ts>_fillcolor.png  uint8 255 / 0 / 128 (sky)

``<ts>`` is a 13-digit millisecond timestamp. A *flat* folder (``<root>/image_data`` and
``<root>/gt_image`` directly, as in third-party GT sample sets) is read too, as the single split
``flat`` with the folder name as sequence. The frame id is ``<sequence>_<ts>``. Frames are listed
sorted by sequence then timestamp and read lazily.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psvdata.errors import DataError
from psvdata.io import read_bytes, read_png
from psvdata.labels import UnknownLabels, decode_orfd_gt
from psvdata.readers.base import (
    RawFrame,
    check_intrinsics,
    check_rotation,
    check_same_size,
    decode_gt,
    list_stems,
    read_calib_lines,
    read_depth_png,
    require_dir,
)

SPLITS = ("training", "validation", "testing")
FLAT_SPLIT = "flat"
IMAGE_DIR = "image_data"
DENSE_DIR = "dense_depth"
SPARSE_DIR = "sparse_depth"
LIDAR_DIR = "lidar_data"
CALIB_DIR = "calib"
GT_DIR = "gt_image"
GT_SUFFIX = "_fillcolor.png"
DEPTH_SCALE = 256.0  # metres = value / 256
LIDAR_FIELDS = 5
CALIB_SIZES = {"cam_K": 9, "cam_RT": 16, "lidar_R": 9, "lidar_T": 3}

LAYOUT = "an ORFD tree <root>/{training,validation,testing}/<sequence>/{image_data,dense_depth,calib,gt_image}"


@dataclass(frozen=True)
class OrfdCalib:
    """Per-frame ORFD calibration (float64): ``cam_K`` (3, 3), ``cam_RT`` (4, 4) vehicle -> camera,
    ``lidar_R`` (3, 3), ``lidar_T`` (3,)."""

    cam_K: np.ndarray
    cam_RT: np.ndarray
    lidar_R: np.ndarray
    lidar_T: np.ndarray

    @property
    def K(self) -> np.ndarray:
        return self.cam_K.copy()


def read_orfd_calib(path: str | Path, image_shape: tuple[int, ...] | None = None) -> OrfdCalib:
    """Parse and validate an ORFD calib file: lines ``key: v1 v2 ...`` (trailing spaces, no final newline).

    Every number must be finite; ``cam_K`` a pinhole matrix with positive focal lengths (principal point
    near the centre of an image of ``image_shape`` (H, W, ...) when given); ``cam_RT`` a rigid transform
    (rotation part orthonormal, last row 0 0 0 1); ``lidar_R`` a rotation.

    Raises:
        DataError: a missing key, a line that does not parse, a wrong count, or a failed check.
    """
    path = Path(path)
    values = read_calib_lines(path, "an ORFD calib file", CALIB_SIZES)
    missing = [k for k in CALIB_SIZES if k not in values]
    if missing:
        raise DataError(path, f"calib keys {list(CALIB_SIZES)}", f"missing key {missing[0]}",
                        "the calib file is truncated or of another format")
    calib = OrfdCalib(values["cam_K"].reshape(3, 3), values["cam_RT"].reshape(4, 4),
                      values["lidar_R"].reshape(3, 3), values["lidar_T"].copy())
    check_intrinsics(path, calib.cam_K, image_shape, key="cam_K")
    check_rotation(path, "cam_RT", calib.cam_RT[:3, :3])
    if not np.allclose(calib.cam_RT[3], (0.0, 0.0, 0.0, 1.0)):
        raise DataError(path, "last row 0 0 0 1 in cam_RT", f"{calib.cam_RT[3].tolist()}")
    check_rotation(path, "lidar_R", calib.lidar_R)
    return calib


@dataclass(frozen=True)
class OrfdFrame(RawFrame):
    """One ORFD frame (``category`` is empty, ``sequence`` the sequence folder)."""

    dense_depth_path: Path
    sparse_depth_path: Path
    lidar_path: Path
    calib_path: Path
    gt_path: Path

    def partners(self) -> dict[str, Path | None]:
        return {"dense_depth": self.dense_depth_path, "calib": self.calib_path, "gt": self.gt_path,
                "sparse_depth": self.sparse_depth_path, "lidar": self.lidar_path}

    def calib(self, image_shape: tuple[int, ...] | None = None) -> OrfdCalib:
        """The validated calibration (principal point checked against ``image_shape`` when given)."""
        return read_orfd_calib(self.calib_path, image_shape)

    def depth(self) -> np.ndarray:
        """(H, W) float32 metres from ``dense_depth`` (0 = none); error if all pixels are 0."""
        return read_depth_png(self.dense_depth_path, DEPTH_SCALE)

    def sparse_depth(self) -> np.ndarray:
        """(H, W) float32 metres from ``sparse_depth``."""
        return read_depth_png(self.sparse_depth_path, DEPTH_SCALE)

    def lidar(self) -> np.ndarray:
        """(N, 5) float32 LiDAR points."""
        path = self.lidar_path
        data = read_bytes(path, "an ORFD LiDAR scan (.bin)")
        if len(data) % (4 * LIDAR_FIELDS) or not data:
            raise DataError(path, f"a non-empty size that is a multiple of {4 * LIDAR_FIELDS} bytes",
                            f"{len(data)} bytes")
        return np.frombuffer(data, dtype="<f4").reshape(-1, LIDAR_FIELDS).copy()

    def label(self, image_shape: tuple[int, ...] | None = None, *, ignore_sky: bool = False,
              unknown: UnknownLabels = "error") -> np.ndarray:
        """(H, W) uint8 label: value > 200 -> 1, else 0 (sky 128 -> 255 with ``ignore_sky``); a value
        other than 255 / 0 / 128 is an error, or (``unknown="ignore"``) 255."""
        gt = read_png(self.gt_path, mode="unchanged")
        if gt.ndim == 3:  # some copies are saved as 3 equal channels
            gt = gt[..., 0]
        if gt.dtype != np.uint8:
            raise DataError(self.gt_path, "an 8-bit grey GT image", f"{gt.dtype}")
        if image_shape is not None:
            check_same_size(self.gt_path, gt.shape, image_shape, "GT image")
        return decode_gt(self.gt_path, decode_orfd_gt, gt, ignore_sky=ignore_sky, unknown=unknown)


class Orfd:
    """ORFD reader (full tree or flat folder, see the module docstring).

    Raises:
        DataError: a missing root, or one with neither split folders nor ``image_data/``.
    """

    name = "orfd"

    def __init__(self, root: str | Path) -> None:
        self.root = require_dir(Path(root), LAYOUT)
        self.flat = (self.root / IMAGE_DIR).is_dir()
        if not self.flat and not any((self.root / s).is_dir() for s in SPLITS):
            found = sorted(p.name for p in self.root.iterdir())[:10]
            raise DataError(self.root, LAYOUT + " (or a flat folder with image_data/)", f"entries {found}")
        self.splits = (FLAT_SPLIT,) if self.flat else SPLITS

    def sequences(self, split: str) -> list[tuple[str, Path]]:
        """(name, folder) of the sequences of ``split``, sorted."""
        if split not in self.splits:
            raise ValueError(f"ORFD split must be one of {self.splits}, got {split!r}")
        if self.flat:
            return [(self.root.name, self.root)]
        base = self.root / split
        return [(p.name, p) for p in sorted(base.iterdir()) if p.is_dir()] if base.is_dir() else []

    def frames(self, split: str = "training") -> list[OrfdFrame]:
        """Frames of ``split`` sorted by sequence then timestamp."""
        out = []
        for seq, folder in self.sequences(split):
            for ts in list_stems(folder / IMAGE_DIR, ".png"):
                out.append(OrfdFrame(
                    frame=f"{seq}_{ts}", split=split, category="", sequence=seq,
                    image_path=folder / IMAGE_DIR / f"{ts}.png",
                    dense_depth_path=folder / DENSE_DIR / f"{ts}.png",
                    sparse_depth_path=folder / SPARSE_DIR / f"{ts}.png",
                    lidar_path=folder / LIDAR_DIR / f"{ts}.bin", calib_path=folder / CALIB_DIR / f"{ts}.txt",
                    gt_path=folder / GT_DIR / f"{ts}{GT_SUFFIX}",
                ))
        return out

    def orphans(self, split: str = "training") -> list[Path]:
        """Depth, calib or GT files with no image."""
        out = []
        for _, folder in self.sequences(split):
            images = set(list_stems(folder / IMAGE_DIR, ".png"))
            for sub, suffix in ((DENSE_DIR, ".png"), (CALIB_DIR, ".txt"), (GT_DIR, GT_SUFFIX)):
                out += [folder / sub / f"{s}{suffix}" for s in list_stems(folder / sub, suffix) if s not in images]
        return sorted(out)
