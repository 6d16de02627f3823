"""What every raw-dataset reader shares: the frame record, listing helpers and layout errors."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from psvdata.errors import DataError
from psvdata.io import read_bytes, read_png, read_png_u16
from psvdata.labels import UnknownLabelError

ROTATION_TOLERANCE = 1e-3  # max |R^T R - I| of a rotation read from a file (real files: ~1e-7)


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
        DataError: a missing file, a line that does not parse, a wrong count for a known key, or a
            NaN / infinite value in a known key.
    """
    path = Path(path)
    text = read_bytes(path, what).decode(errors="replace")
    values: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(text.splitlines(), 1):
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
            check_finite(path, key, numbers)
            values[key] = numbers
    return values


def check_finite(path: Path, key: str, values: np.ndarray | float) -> None:
    """DataError naming ``key`` when any of ``values`` is NaN or infinite."""
    values = np.asarray(values, dtype=np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        raise DataError(path, f"finite numbers for {key}", f"{int(bad.sum())} NaN or infinite of {values.size} "
                        f"({values.ravel()[bad.ravel()][:3].tolist()})")


def check_intrinsics(path: Path, K: np.ndarray, image_shape: tuple[int, ...] | None = None, *,
                     key: str = "K") -> None:
    """Validate a (3, 3) pinhole matrix read from ``path``.

    Checks: finite; focal lengths ``K[0, 0]``, ``K[1, 1]`` > 0; last row (0, 0, 1); with ``image_shape``
    (H, W, ...), the principal point inside the central half of the image (``|cx - (W - 1) / 2| <= W / 4``,
    likewise cy): a camera's principal point sits near the image centre, so one far from it means the
    image was resized or cropped relative to its calibration (e.g. a half-size image, cx beyond the width).
    """
    K = np.asarray(K, dtype=np.float64)
    check_finite(path, key, K)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if fx <= 0 or fy <= 0:
        raise DataError(path, f"positive focal lengths in {key}", f"fx={fx:g}, fy={fy:g}")
    if not np.allclose(K[2], (0.0, 0.0, 1.0)):
        raise DataError(path, f"last row 0 0 1 in {key}", f"{K[2].tolist()}")
    if image_shape is not None:
        h, w = int(image_shape[0]), int(image_shape[1])
        if abs(cx - (w - 1) / 2) > w / 4 or abs(cy - (h - 1) / 2) > h / 4:
            raise DataError(path, f"a principal point near the centre of the {h}x{w} (HxW) image "
                            f"(cx in [{(w - 1) / 2 - w / 4:.1f}, {(w - 1) / 2 + w / 4:.1f}], cy in "
                            f"[{(h - 1) / 2 - h / 4:.1f}, {(h - 1) / 2 + h / 4:.1f}])", f"cx={cx:g}, cy={cy:g}",
                            "the image was resized or cropped relative to its calibration, or they do not belong "
                            "together")


def check_rotation(path: Path, key: str, R: np.ndarray) -> None:
    """DataError when the (3, 3) ``R`` is not a rotation (``|R^T R - I| <= ROTATION_TOLERANCE``, det > 0)."""
    R = np.asarray(R, dtype=np.float64)
    check_finite(path, key, R)
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if error > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
        raise DataError(path, f"a rotation in {key} (orthonormal within {ROTATION_TOLERANCE:g}, det +1)",
                        f"max |R^T R - I| = {error:.3g}, det {np.linalg.det(R):.3g}")


def require_dir(path: Path, expected: str, hint: str = "") -> Path:
    """``path`` if it is a directory, else a DataError naming the expected layout."""
    if not path.is_dir():
        found = "a file" if path.exists() else "no such directory"
        raise DataError(path, expected, found, hint)
    return path


def list_stems(folder: Path, suffix: str) -> list[str]:
    """Sorted stems of the entries ``*suffix`` directly inside ``folder`` that are not folders ([] when it is
    missing). Broken links and symlink loops are listed, so that reading them fails with a named error
    instead of the frame silently disappearing."""
    if not folder.is_dir():
        return []
    return sorted(p.name[: -len(suffix)] for p in folder.iterdir() if p.name.endswith(suffix) and not p.is_dir())


def check_same_size(path: Path, shape: tuple[int, ...], image_shape: tuple[int, ...], what: str) -> None:
    """DataError when ``shape`` (H, W) of ``path`` differs from the image's (H, W)."""
    if tuple(shape[:2]) != tuple(image_shape[:2]):
        raise DataError(path, f"a {what} of the image's size {image_shape[0]}x{image_shape[1]} (HxW)",
                        f"size {shape[0]}x{shape[1]}", "image and partner file do not belong together")


def decode_gt(path: Path, decode: Callable[..., np.ndarray], gt: np.ndarray, **options: Any) -> np.ndarray:
    """``decode(gt, **options)`` with a GT value outside the dataset's table raised as a DataError naming
    ``path``, the values found and their pixel counts."""
    try:
        return decode(gt, **options)
    except UnknownLabelError as exc:
        raise DataError(path, f"only {exc.table}", str(exc).partition(": ")[2] + f" ({sum(exc.counts)} of "
                        f"{exc.total} pixels)", "repaint the GT, or set convert.<dataset>.unknown_labels: ignore "
                        "(--unknown-labels ignore) to treat those pixels as not evaluated") from exc


def read_depth_png(path: Path, scale: float) -> np.ndarray:
    """uint16 depth PNG -> (H, W) float32 metres (value / scale, 0 = none); error if it holds no depth."""
    raw = read_png_u16(path)
    if not raw.any():
        raise DataError(path, "a depth map with some valid (non-zero) pixels", "all pixels 0")
    return raw.astype(np.float32) / np.float32(scale)
