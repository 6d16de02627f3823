"""Shape checks shared by the geometry functions (ValueError naming expected vs actual)."""

from __future__ import annotations

from typing import Any

import numpy as np


def as_matrix(value: Any, name: str, shapes: tuple[tuple[int, int], ...]) -> np.ndarray:
    """``value`` as a float64 array whose shape is one of ``shapes``, else ValueError."""
    array = np.asarray(value, dtype=np.float64)
    if array.shape not in shapes:
        expected = " or ".join(f"({r},{c})" for r, c in shapes)
        raise ValueError(f"{name}: expected shape {expected}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: expected finite values, got non-finite entries")
    return array


def pad44(matrix: np.ndarray) -> np.ndarray:
    """A (3,3), (3,4) or (4,4) transform padded to (4,4) with the row ``[0 0 0 1]`` (and zero column)."""
    out = np.eye(4)
    out[: matrix.shape[0], : matrix.shape[1]] = matrix
    return out


def check_image_size(height: int, width: int) -> tuple[int, int]:
    """(height, width) as positive ints, else ValueError."""
    h, w = int(height), int(width)
    if h <= 0 or w <= 0 or h != height or w != width:
        raise ValueError(f"image size: expected positive integers, got height={height!r}, width={width!r}")
    return h, w


def check_depth2d(depth: Any, name: str = "depth") -> np.ndarray:
    """A 2-D real array of depths (metres, 0 = invalid) as float32; ValueError on a wrong shape."""
    array = np.asarray(depth)
    if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"{name}: expected shape (H, W), got {array.shape}")
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise ValueError(f"{name}: expected a real-valued array, got dtype {array.dtype}")
    return array.astype(np.float32, copy=False)
