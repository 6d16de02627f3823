"""INDOOR RGB-D reader (our layout; the paper's indoor set is not public).

Expected tree (data-spec section 4)::

    <root>/<sequence>/rgb/<stem>.png      8-bit RGB
    <root>/<sequence>/depth/<stem>.png    uint16, metres = value / depth_scale, 0 = none
    <root>/<sequence>/camera.json         {"fx", "fy", "cx", "cy", "depth_scale"} (+ optional
                                          "camera_height_m", "camera_pitch_rad")

No ground truth. The frame id is ``<sequence>_<stem>``; the single split is ``all``. Frames are listed
sorted by sequence then stem and read lazily.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psvdata.errors import DataError
from psvdata.io import read_json
from psvdata.readers.base import RawFrame, check_intrinsics, list_stems, read_depth_png, require_dir

SPLITS = ("all",)
RGB_DIR = "rgb"
DEPTH_DIR = "depth"
CAMERA_FILE = "camera.json"
CAMERA_KEYS = ("fx", "fy", "cx", "cy", "depth_scale")
OPTIONAL_KEYS = ("camera_height_m", "camera_pitch_rad")

LAYOUT = "an INDOOR tree <root>/<sequence>/{rgb,depth}/<stem>.png + <root>/<sequence>/camera.json"


@dataclass(frozen=True)
class IndoorCamera:
    """Intrinsics (pixels), depth scale (value per metre) and optional height (m) / pitch (rad, + = down)."""

    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float
    camera_height_m: float | None = None
    camera_pitch_rad: float | None = None

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def read_indoor_camera(path: str | Path, image_shape: tuple[int, ...] | None = None) -> IndoorCamera:
    """Parse and validate ``camera.json``: finite numbers, fx, fy, cx, cy, depth_scale > 0, and with
    ``image_shape`` (H, W, ...) the principal point near the image's centre; DataError naming the key."""
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict):
        raise DataError(path, "a JSON object", type(data).__name__)
    values = {}
    for key in CAMERA_KEYS + OPTIONAL_KEYS:
        value = data.get(key)
        if key in OPTIONAL_KEYS and value is None:
            continue
        if (not isinstance(value, (int, float)) or isinstance(value, bool) or not np.isfinite(value)
                or (key in CAMERA_KEYS and value <= 0)):
            raise DataError(path, f"a positive finite number {key!r}" if key in CAMERA_KEYS
                            else f"a finite number {key!r}", f"{value!r}" if key in data else "no such key")
        values[key] = float(value)
    camera = IndoorCamera(**values)
    check_intrinsics(path, camera.K, image_shape)
    return camera


@dataclass(frozen=True)
class IndoorFrame(RawFrame):
    """One INDOOR frame (``category`` empty)."""

    depth_path: Path
    camera_path: Path

    def partners(self) -> dict[str, Path | None]:
        return {"depth": self.depth_path, "camera": self.camera_path}

    def camera(self, image_shape: tuple[int, ...] | None = None) -> IndoorCamera:
        """The validated camera (principal point checked against ``image_shape`` when given)."""
        return read_indoor_camera(self.camera_path, image_shape)

    def depth(self, depth_scale: float) -> np.ndarray:
        """(H, W) float32 metres (value / depth_scale); error if all pixels are 0."""
        return read_depth_png(self.depth_path, depth_scale)


class Indoor:
    """INDOOR reader.

    Raises:
        DataError: a missing root, or one with no ``<sequence>/rgb`` folder.
    """

    name = "indoor"
    splits = SPLITS

    def __init__(self, root: str | Path) -> None:
        self.root = require_dir(Path(root), LAYOUT)
        self._sequences = sorted(p.name for p in self.root.iterdir() if (p / RGB_DIR).is_dir())
        if not self._sequences:
            found = sorted(p.name for p in self.root.iterdir())[:10]
            raise DataError(self.root, LAYOUT, f"no <sequence>/rgb folder (entries {found})")

    def frames(self, split: str = "all") -> list[IndoorFrame]:
        """All frames sorted by sequence then stem."""
        if split not in SPLITS:
            raise ValueError(f"INDOOR split must be one of {SPLITS}, got {split!r}")
        out = []
        for seq in self._sequences:
            folder = self.root / seq
            for stem in list_stems(folder / RGB_DIR, ".png"):
                out.append(IndoorFrame(frame=f"{seq}_{stem}", split=split, category="", sequence=seq,
                                       image_path=folder / RGB_DIR / f"{stem}.png",
                                       depth_path=folder / DEPTH_DIR / f"{stem}.png", camera_path=folder / CAMERA_FILE))
        return out

    def orphans(self, split: str = "all") -> list[Path]:
        """Depth files with no RGB image."""
        out = []
        for seq in self._sequences:
            folder = self.root / seq
            rgb = set(list_stems(folder / RGB_DIR, ".png"))
            out += [folder / DEPTH_DIR / f"{s}.png" for s in list_stems(folder / DEPTH_DIR, ".png") if s not in rgb]
        return sorted(out)
