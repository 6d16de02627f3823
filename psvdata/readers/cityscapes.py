"""Cityscapes reader (leftImg8bit, disparity, camera, gtFine).

Expected tree::

    <root>/leftImg8bit/<split>/<city>/<city>_<seq>_<frame>_leftImg8bit.png   RGB (2048x1024)
    <root>/disparity/<split>/<city>/<city>_<seq>_<frame>_disparity.png       uint16, d = (p - 1) / 256
    <root>/camera/<split>/<city>/<city>_<seq>_<frame>_camera.json            per-frame calibration
    <root>/gtFine/<split>/<city>/<city>_<seq>_<frame>_gtFine_labelIds.png    uint8 label ids

Splits ``train``, ``val``, ``test`` (test has no usable GT). The frame id is ``<city>_<seq>_<frame>``;
``category`` and ``sequence`` are the city. Frames are listed sorted by city then id, read lazily.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psvdata.errors import DataError
from psvdata.io import read_json, read_png, read_png_u16
from psvdata.labels import UnknownLabels, decode_cityscapes_label_ids
from psvdata.readers.base import RawFrame, check_intrinsics, check_same_size, decode_gt, list_stems, require_dir

SPLITS = ("train", "val", "test")
IMAGE_DIR = "leftImg8bit"
DISPARITY_DIR = "disparity"
CAMERA_DIR = "camera"
GT_DIR = "gtFine"
IMAGE_SUFFIX = "_leftImg8bit.png"
DISPARITY_SUFFIX = "_disparity.png"
CAMERA_SUFFIX = "_camera.json"
GT_SUFFIX = "_gtFine_labelIds.png"
EXTRINSIC_KEYS = ("baseline", "pitch", "roll", "yaw", "x", "y", "z")
INTRINSIC_KEYS = ("fx", "fy", "u0", "v0")

LAYOUT = "a Cityscapes tree <root>/{leftImg8bit,disparity,camera,gtFine}/<split>/<city>/"


@dataclass(frozen=True)
class CityscapesCamera:
    """Per-frame calibration: intrinsics in pixels, baseline and position in metres, angles in radians.

    ``z`` is the camera height above the ground of the vehicle frame; positive ``pitch`` looks down.
    """

    fx: float
    fy: float
    u0: float
    v0: float
    baseline: float
    pitch: float
    roll: float
    yaw: float
    x: float
    y: float
    z: float

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsics."""
        return np.array([[self.fx, 0.0, self.u0], [0.0, self.fy, self.v0], [0.0, 0.0, 1.0]])


def read_cityscapes_camera(path: str | Path, image_shape: tuple[int, ...] | None = None) -> CityscapesCamera:
    """Parse and validate ``*_camera.json`` ``{"extrinsic": {...}, "intrinsic": {...}}``.

    Every value must be a finite number; ``fx``, ``fy`` and ``baseline`` > 0; with ``image_shape``
    (H, W, ...) the principal point (u0, v0) must lie near the image's centre.

    Raises:
        DataError: a missing or non-numeric key, or a failed check (naming the key).
    """
    path = Path(path)
    data = read_json(path)
    values = {}
    for section, keys in (("extrinsic", EXTRINSIC_KEYS), ("intrinsic", INTRINSIC_KEYS)):
        part = data.get(section) if isinstance(data, dict) else None
        if not isinstance(part, dict):
            raise DataError(path, f"a JSON object with an {section!r} mapping", f"keys {sorted(data)[:10]}"
                            if isinstance(data, dict) else type(data).__name__)
        for key in keys:
            value = part.get(key)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not np.isfinite(value):
                raise DataError(path, f"a finite number {section}.{key}", f"{part.get(key, 'no such key')!r}")
            values[key] = float(value)
    if values["baseline"] <= 0:
        raise DataError(path, "a positive extrinsic.baseline (metres)", f"baseline={values['baseline']}")
    camera = CityscapesCamera(**values)
    check_intrinsics(path, camera.K, image_shape, key="intrinsic")
    return camera


@dataclass(frozen=True)
class CityscapesFrame(RawFrame):
    """One Cityscapes frame."""

    disparity_path: Path
    camera_path: Path
    gt_path: Path | None

    def partners(self) -> dict[str, Path | None]:
        return {"disparity": self.disparity_path, "camera": self.camera_path, "gt": self.gt_path}

    def camera(self, image_shape: tuple[int, ...] | None = None) -> CityscapesCamera:
        """The validated calibration (principal point checked against ``image_shape`` when given)."""
        return read_cityscapes_camera(self.camera_path, image_shape)

    def disparity(self) -> np.ndarray:
        """(H, W) uint16 raw disparity PNG values (0 invalid; d = (p - 1) / 256 pixels)."""
        return read_png_u16(self.disparity_path)

    def label(self, image_shape: tuple[int, ...] | None = None, *, ignore_void: bool = False,
              unknown: UnknownLabels = "error") -> np.ndarray:
        """(H, W) uint8 label: road 1, rest 0 (ids 0-3 -> 255 with ``ignore_void``); an id outside the
        Cityscapes table is an error, or (``unknown="ignore"``) 255."""
        if self.gt_path is None:
            raise DataError(self.image_path, "a frame with gtFine labels", f"split {self.split} has no GT")
        ids = read_png(self.gt_path, mode="unchanged")
        if ids.ndim != 2 or ids.dtype != np.uint8:
            raise DataError(self.gt_path, "a single-channel 8-bit label-id PNG", f"{ids.dtype} {ids.shape}")
        if image_shape is not None:
            check_same_size(self.gt_path, ids.shape, image_shape, "label map")
        return decode_gt(self.gt_path, decode_cityscapes_label_ids, ids, ignore_void=ignore_void, unknown=unknown)


class Cityscapes:
    """Cityscapes reader.

    Args:
        root: the tree described in the module docstring.
        cities: cities kept (None or empty: all).
    Raises:
        DataError: a missing root or one without ``leftImg8bit/``.
    """

    name = "cityscapes"
    splits = SPLITS

    def __init__(self, root: str | Path, cities: tuple[str, ...] | None = None) -> None:
        self.root = require_dir(Path(root), LAYOUT)
        require_dir(self.root / IMAGE_DIR, LAYOUT, "point --root at the folder holding leftImg8bit/")
        self.cities = tuple(cities) if cities else None

    def frames(self, split: str = "train") -> list[CityscapesFrame]:
        """Frames of ``split`` sorted by city then id ([] when the split is absent)."""
        if split not in SPLITS:
            raise ValueError(f"Cityscapes split must be one of {SPLITS}, got {split!r}")
        base = self.root / IMAGE_DIR / split
        cities = sorted(p.name for p in base.iterdir() if p.is_dir()) if base.is_dir() else []
        out = []
        for city in cities:
            if self.cities is not None and city not in self.cities:
                continue
            for stem in list_stems(base / city, IMAGE_SUFFIX):
                out.append(CityscapesFrame(
                    frame=stem, split=split, category=city, sequence=city,
                    image_path=base / city / f"{stem}{IMAGE_SUFFIX}",
                    disparity_path=self.root / DISPARITY_DIR / split / city / f"{stem}{DISPARITY_SUFFIX}",
                    camera_path=self.root / CAMERA_DIR / split / city / f"{stem}{CAMERA_SUFFIX}",
                    gt_path=None if split == "test" else self.root / GT_DIR / split / city / f"{stem}{GT_SUFFIX}",
                ))
        return out

    def orphans(self, split: str = "train") -> list[Path]:
        """Disparity, camera or label files with no image."""
        images = {(f.category, f.frame) for f in self.frames(split)}
        out = []
        for folder, suffix in ((DISPARITY_DIR, DISPARITY_SUFFIX), (CAMERA_DIR, CAMERA_SUFFIX), (GT_DIR, GT_SUFFIX)):
            base = self.root / folder / split
            if not base.is_dir():
                continue
            for city in sorted(p.name for p in base.iterdir() if p.is_dir()):
                if self.cities is not None and city not in self.cities:
                    continue
                stems = list_stems(base / city, suffix)
                out += [base / city / f"{s}{suffix}" for s in stems if (city, s) not in images]
        return sorted(out)
