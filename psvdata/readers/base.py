"""What every raw-dataset reader shares: the frame record, listing helpers and layout errors."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psvdata.errors import DataError
from psvdata.io import read_png, read_png_u16


@dataclass(frozen=True)
class RawFrame:
    """One raw frame: where its files are (or should be). Nothing is read until a method is called.

    Attributes:
        frame: id, unique within the raw split (the prepared ``<frame>`` name).
        split: raw split name (``training``, ``val``, ...).
        category: KITTI category (``um``...), Cityscapes city, else ``""``.
        sequence: ORFD / INDOOR sequence, Cityscapes city, else ``""``.
        image_path: the RGB image.
    """

    frame: str
    split: str
    category: str
    sequence: str
    image_path: Path

    def image(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""
        return read_png(self.image_path, mode="rgb")

    def partners(self) -> dict[str, Path | None]:
        """Files that belong with the image, by role (None: the dataset has no such file here)."""
        return {}

    def sources(self) -> list[Path]:
        """Every existing raw file this frame is made of (for up-to-date checks)."""
        return [self.image_path] + [p for p in self.partners().values() if p is not None and p.exists()]


def read_calib_lines(path: str | Path, what: str, sizes: dict[str, int]) -> dict[str, np.ndarray]:
    """Parse a ``KEY: float float ...`` calibration text file (blank lines ignored).

    Args:
        what: the file's kind for messages, e.g. ``"a KITTI calib file"``.
        sizes: number of values of each known key; unknown keys are parsed and dropped.
    Returns:
        Flat float64 arrays of the known keys present (checking for missing keys is the caller's).
    Raises:
        DataError: a missing file, a line that does not parse, or a wrong count for a known key.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, what, "no such file")
    values: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        if not line.strip():
            continue
        key, sep, rest = line.partition(":")
        key = key.strip()
        try:
            numbers = np.array(rest.split(), dtype=np.float64)
        except ValueError:
            numbers = None
        if not sep or numbers is None:
            raise DataError(path, "lines 'KEY: float float ...'", f"line {lineno}: {line[:60]!r}")
        if key in sizes:
            if numbers.size != sizes[key]:
                raise DataError(path, f"{sizes[key]} values for {key}", f"{numbers.size} on line {lineno}")
            values[key] = numbers
    return values


def require_dir(path: Path, expected: str, hint: str = "") -> Path:
    """``path`` if it is a directory, else a DataError naming the expected layout."""
    if not path.is_dir():
        found = "a file" if path.exists() else "no such directory"
        raise DataError(path, expected, found, hint)
    return path


def list_stems(folder: Path, suffix: str) -> list[str]:
    """Sorted stems of the files ``*suffix`` directly inside ``folder`` ([] when it is missing)."""
    if not folder.is_dir():
        return []
    return sorted(p.name[: -len(suffix)] for p in folder.iterdir() if p.name.endswith(suffix) and p.is_file())


def check_same_size(path: Path, shape: tuple[int, ...], image_shape: tuple[int, ...], what: str) -> None:
    """DataError when ``shape`` (H, W) of ``path`` differs from the image's (H, W)."""
    if tuple(shape[:2]) != tuple(image_shape[:2]):
        raise DataError(path, f"a {what} of the image's size {image_shape[0]}x{image_shape[1]} (HxW)",
                        f"size {shape[0]}x{shape[1]}", "image and partner file do not belong together")


def read_depth_png(path: Path, scale: float) -> np.ndarray:
    """uint16 depth PNG -> (H, W) float32 metres (value / scale, 0 = none); error if it holds no depth."""
    raw = read_png_u16(path)
    if not raw.any():
        raise DataError(path, "a depth map with some valid (non-zero) pixels", "all pixels 0")
    return raw.astype(np.float32) / np.float32(scale)
