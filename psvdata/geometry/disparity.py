"""Cityscapes stereo disparity -> depth (data-spec section 2), and disparity-aware resizing.

Encoding: a raw 16-bit PNG value ``p`` means disparity ``d = (p - 1) / 256`` pixels for ``p > 1``;
``p = 0`` (no match) and ``p = 1`` (``d = 0``, infinitely far) are invalid. Depth ``Z = baseline fx / d``.

Decision: depths beyond ``max_depth`` are **dropped** (set to 0 = invalid), not clipped: a clipped
value would put a fake wall at ``max_depth`` and give the normal estimator a false plane, while tiny
disparities are mostly matching noise (sky, ego-car hood). Depths equal to ``max_depth`` are kept.
"""

from __future__ import annotations

import numpy as np

from psvdata.geometry._checks import as_matrix


def _check_raw(disparity: np.ndarray) -> np.ndarray:
    raw = np.asarray(disparity)
    if raw.ndim != 2:
        raise ValueError(f"disparity: expected shape (H, W), got {raw.shape}")
    if not np.issubdtype(raw.dtype, np.integer):
        raise ValueError(
            f"disparity: expected the raw integer PNG values (uint16), got dtype {raw.dtype}; "
            "read the PNG with cv2.IMREAD_UNCHANGED and pass it undecoded"
        )
    if raw.size and (raw.min() < 0 or raw.max() > 65535):
        raise ValueError(f"disparity: expected raw values in [0, 65535], got [{raw.min()}, {raw.max()}]")
    return raw


def disparity_to_depth(
    disparity: np.ndarray, baseline: float, fx: float, *, max_depth: float = 80.0
) -> np.ndarray:
    """Depth in metres from raw Cityscapes disparity values.

    Args:
        disparity: (H,W) raw uint16 PNG values p (``d = (p - 1) / 256`` px, ``p <= 1`` invalid).
        baseline: stereo baseline in metres (> 0), from the frame's camera json.
        fx: focal length in pixels (> 0), from the frame's camera json.
        max_depth: depths above this (metres) are dropped to 0 (see the module docstring).

    Returns:
        (H,W) float32 depth in metres, 0 = invalid.
    """
    raw = _check_raw(disparity)
    for name, value in (("baseline", baseline), ("fx", fx), ("max_depth", max_depth)):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")
    valid = raw > 1
    d = (raw.astype(np.float64) - 1.0) / 256.0
    depth = np.zeros(raw.shape, dtype=np.float64)
    depth[valid] = float(baseline) * float(fx) / d[valid]
    depth[depth > max_depth] = 0.0
    return depth.astype(np.float32)


def resize_disparity(
    disparity: np.ndarray, K: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """Resize raw disparity with nearest-neighbour sampling, scaling values and intrinsics.

    Pixel centres at integer coordinates: output pixel ``j`` samples input ``floor((j + 0.5) W / W')``
    (likewise rows), and the intrinsics follow the same map: ``fx' = fx sx``, ``cx' = (cx + 0.5) sx - 0.5``
    (``sx = W' / W``; likewise fy, cy with ``sy``). Disparity is horizontal, so ``d' = d sx``, stored
    back in the raw encoding ``p' = 1 + round((p - 1) sx)`` (clipped to 65535; a disparity that rounds
    to 0 becomes ``p' = 1``, invalid); invalid values (0, 1) stay as they are. Depth from the result is
    unchanged up to that rounding: ``baseline fx' / d' = baseline fx / d``.

    Args:
        disparity: (H,W) raw uint16 values.
        K: (3,3) intrinsics of the input image.
        height, width: output size in pixels.

    Returns:
        (height, width) uint16 raw disparity and the (3,3) float64 intrinsics of the resized image.
    """
    raw = _check_raw(disparity)
    k = as_matrix(K, "K", ((3, 3),))
    h0, w0 = raw.shape
    if int(height) <= 0 or int(width) <= 0:
        raise ValueError(f"output size: expected positive integers, got height={height!r}, width={width!r}")
    sx, sy = width / w0, height / h0
    src_c = np.minimum(np.floor((np.arange(width) + 0.5) / sx).astype(np.int64), w0 - 1)
    src_r = np.minimum(np.floor((np.arange(height) + 0.5) / sy).astype(np.int64), h0 - 1)
    sampled = raw[src_r[:, None], src_c[None, :]].astype(np.float64)
    valid = sampled > 1
    out = np.where(valid, np.clip(1.0 + np.round((sampled - 1.0) * sx), 1, 65535), sampled)
    k2 = k.copy()
    k2[0, 0] *= sx
    k2[1, 1] *= sy
    k2[0, 1] *= sx
    k2[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
    k2[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
    return out.astype(np.uint16), k2
