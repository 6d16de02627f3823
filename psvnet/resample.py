"""Resampling between the three pixel grids of the pipeline, in one place.

* the **original image** (H, W) of a frame, where labels are scored and masks are written;
* the **fed box** (:func:`crop_box`): the part of it that meets the network, the whole image
  (``fit = resize``) or its full-width bottom band (``bottom_crop``);
* the **network input** (h, w): the fed box resized; normals by the mean of the *measured* normals
  (:func:`resize_normals`, :func:`resize_normals_batch` for batches on any device), RGB by exact area
  weights (:func:`area_resize`).

Back to the original image: a polyline's vertices by :func:`to_original` and rendered there at full
resolution (:func:`render_original`), a probability map by bilinear upsampling of the fed box
(:func:`to_label_size`); :func:`at_original_size` picks one by the method's ``renders_polyline``.
Used by the torch datasets (``psvnet.data``), ``predict``, ``evaluate``, the ``Predictor`` API and the
planner, so training, scoring and deployment resample alike.
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from psvnet.metrics import navigable

Fit = Literal["resize", "bottom_crop"]


MISSING_NORMAL = (0.0, 0.0, -1.0)  # SNE's normal where depth is missing (psvdata.geometry.normals)
MIN_MEASURED_SHARE = 0.5  # a resized cell with less measured area than this is "missing"


def area_weights(n_in: int, n_out: int) -> np.ndarray:
    """(n_out, n_in) float64 matrix of exact area averaging along one axis: row ``i`` holds the share
    of input pixel ``j`` covered by output pixel ``i`` (pixel edges at ``i * n_in / n_out``), rows sum
    to 1. Upsampling (n_out > n_in) gives nearest-neighbour-like box weights."""
    edges = np.arange(n_out + 1) * (n_in / n_out)
    lo, hi = edges[:-1, None], edges[1:, None]
    j = np.arange(n_in)[None, :]
    overlap = np.clip(np.minimum(hi, j + 1) - np.maximum(lo, j), 0.0, None)
    return overlap / overlap.sum(axis=1, keepdims=True)


def resize_normals(normals: np.ndarray, size: tuple[int, int], min_share: float = MIN_MEASURED_SHARE) -> np.ndarray:
    """Resize a normal map by averaging only its *measured* normals (**decision**, issue 17).

    Each output cell is the area-weighted mean of the input normals it covers that are not the
    missing-depth sentinel (0, 0, -1), renormalised to unit length; a cell whose measured share of
    area is below ``min_share`` is the sentinel. So noise is averaged over the whole cell (bilinear
    would point-sample it at large downscales) and the sentinel never mixes into a valid normal.

    Args:
        normals: (3, H, W) float normals in [-1, 1] (SNE output).
        size: output (h, w) in pixels.
        min_share: the least measured area share of a valid output cell.

    Returns:
        (3, h, w) float32 normals.
    """
    if normals.ndim != 3 or normals.shape[0] != 3:
        raise ValueError(f"resize_normals: expected (3, H, W) normals, got shape {normals.shape}")
    x = np.asarray(normals, np.float32)
    sentinel = np.asarray(MISSING_NORMAL, np.float32)[:, None, None]
    measured = np.abs(x - sentinel).max(axis=0) > 1e-3
    wh = area_weights(x.shape[1], size[0]).astype(np.float32)
    ww = area_weights(x.shape[2], size[1]).astype(np.float32)
    stacked = np.concatenate([x * measured, measured[None].astype(np.float32)])  # (4, H, W)
    pooled = (wh @ stacked) @ ww.T  # (4, h, w): separable area averaging
    mean, share = pooled[:3], pooled[3]
    norm = np.linalg.norm(mean, axis=0)
    valid = (share >= min_share) & (norm > 1e-6)
    out = np.where(valid, mean / np.where(valid, norm, 1.0), sentinel)
    return out.astype(np.float32)


def area_taps(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`area_weights` as a band: each output pixel's (at most ``k``) non-zero weights.

    Returns:
        ``(index, weight)``: (n_out, k) int64 first-to-last input pixel of each output pixel's run (padded
        by repeating the last one) and their float32 weights (0 on the padding), so that
        ``sum_t weight[i, t] * x[index[i, t]] == (area_weights(n_in, n_out) @ x)[i]`` up to float32 round-off.
    """
    weights = area_weights(n_in, n_out).astype(np.float32)
    nonzero = weights != 0
    first = nonzero.argmax(axis=1)
    last = n_in - 1 - nonzero[:, ::-1].argmax(axis=1)
    k = int((last - first).max()) + 1
    index = first[:, None] + np.arange(k)[None, :]
    inside = index <= last[:, None]
    index = np.minimum(index, last[:, None])
    weight = np.where(inside, np.take_along_axis(weights, index, axis=1), np.float32(0.0)).astype(np.float32)
    return index.astype(np.int64), weight


BANDED_MAX_TAPS = 8  # area resizes whose output pixels cover at most this many input pixels per axis go banded


def _area_resize_axis(x: torch.Tensor, dim: int, n_out: int) -> torch.Tensor:
    """Area-average ``x`` along ``dim`` (2 or 3) to ``n_out`` pixels with the weights of :func:`area_weights`:
    a sum of ``k`` weighted gathers where the band is narrow (downscales by up to ~7x and every upscale),
    else the dense matrix product."""
    n_in = int(x.shape[dim])  # plain ints also while tracing (ONNX export)
    index, weight = area_taps(n_in, n_out)
    if index.shape[1] > BANDED_MAX_TAPS:
        w = torch.from_numpy(area_weights(n_in, n_out).astype(np.float32)).to(x.device)
        return w @ x if dim == 2 else x @ w.T
    shape = (1, 1, n_out, 1) if dim == 2 else (1, 1, 1, n_out)
    index_t = torch.from_numpy(index).to(x.device)
    weight_t = torch.from_numpy(weight).to(x.device)
    out = x.index_select(dim, index_t[:, 0]) * weight_t[:, 0].view(shape)
    for t in range(1, index.shape[1]):
        out = out + x.index_select(dim, index_t[:, t]) * weight_t[:, t].view(shape)
    return out


def resize_normals_batch(normals: torch.Tensor, size: tuple[int, int],
                         min_share: float = MIN_MEASURED_SHARE) -> torch.Tensor:
    """:func:`resize_normals` for a batch on any device: (B, 3, H, W) -> (B, 3, h, w) float32 (the same
    area weights, the same measured-normals rule). The separable averaging runs rows first, then columns,
    as weighted gathers of the few input pixels under each output pixel (:func:`area_taps`; the same
    sums as the dense matrix products to float32 round-off, ~50x faster at 375x1242 -> 192x624 on a CPU)."""
    if normals.ndim != 4 or normals.shape[1] != 3:
        raise ValueError(f"resize_normals_batch: expected (B, 3, H, W) normals, got shape {tuple(normals.shape)}")
    x = normals.float()
    sentinel = x.new_tensor(MISSING_NORMAL).view(1, 3, 1, 1)
    measured = ((x - sentinel).abs().amax(1, keepdim=True) > 1e-3).float()
    stacked = torch.cat([x * measured, measured], 1)  # (B, 4, H, W)
    pooled = _area_resize_axis(_area_resize_axis(stacked, 2, size[0]), 3, size[1])  # (B, 4, h, w)
    mean, share = pooled[:, :3], pooled[:, 3:]
    # the length over the 3 channels written out: torch's strided vector norm over dim 1 is ~10x slower on CPU
    norm = (pooled[:, 0:1].square() + pooled[:, 1:2].square() + pooled[:, 2:3].square()).sqrt()
    valid = (share >= min_share) & (norm > 1e-6)
    return torch.where(valid, mean / norm.clamp(min=1e-6), sentinel)


def crop_box(height: int, width: int, size: tuple[int, int], fit: Fit) -> tuple[int, int, int, int]:
    """Source box (top, bottom, left, right) fed to the network for an image of (height, width).

    ``resize`` takes the whole image; ``bottom_crop`` takes the full-width bottom band whose aspect
    ratio equals that of ``size`` (H, W): how ORFD (16:9) meets a KITTI-trained (3.3:1) network.
    """
    if fit == "resize":
        return 0, height, 0, width
    if fit == "bottom_crop":
        band = min(height, round(width * size[0] / size[1]))
        return height - band, height, 0, width
    raise ValueError(f"fit must be 'resize' or 'bottom_crop', got {fit!r}")


def to_original(polyline: np.ndarray, input_size: tuple[int, int], box: tuple[int, int, int, int]) -> np.ndarray:
    """(T, 2) vertices in input pixels -> original image pixels, through the crop ``box`` (top, bottom, left, right)."""
    h, w = input_size
    top, bottom, left, right = box
    sx, sy = (right - left) / w, (bottom - top) / h
    return np.stack([(polyline[:, 0] + 0.5) * sx - 0.5 + left, (polyline[:, 1] + 0.5) * sy - 0.5 + top], axis=1)


def to_label_size(prob: np.ndarray, label_shape: tuple[int, int], input_size: tuple[int, int],
                  fit: str) -> np.ndarray:
    """Bring a probability map at the network input size back to the label's original size.

    Args:
        prob: (h, w) float probability at the input size ``input_size`` = (h, w).
        label_shape: (H, W) of the original label (= original image).
        fit: ``resize`` (whole image was fed) or ``bottom_crop`` (the bottom band of aspect h/w was fed).

    Returns:
        (H, W) float32: bilinear upsampling (half-pixel centres) of ``prob`` over the fed box; 0
        (non-navigable) outside it.
    """
    prob = np.asarray(prob, dtype=np.float32)
    if prob.shape != tuple(input_size):
        raise ValueError(f"to_label_size: prediction of shape {prob.shape} is not at the input size "
                         f"{tuple(input_size)}")
    height, width = int(label_shape[0]), int(label_shape[1])
    top, bottom, left, right = crop_box(height, width, input_size, fit)  # type: ignore[arg-type]
    out = np.zeros((height, width), np.float32)
    out[top:bottom, left:right] = cv2.resize(prob, (right - left, bottom - top), interpolation=cv2.INTER_LINEAR)
    return out


def render_original(method, polyline: np.ndarray, shape: tuple[int, int], input_size: tuple[int, int],
                    fit: str) -> tuple[np.ndarray, np.ndarray]:
    """Render a polyline predicted at the input size as the hard mask of the original image.

    The vertices are mapped into the fed crop box and rendered there at full resolution (the polyline
    is resolution-free; upsampling a 96x320 mask would make its boundary blocky); outside the box is
    non-navigable.

    Args:
        method: a method with ``render(polyline (1, T, 2), hard, size)`` (PSV-Net).
        polyline: (T, 2) vertices in input pixels.
        shape: (H, W) of the original image; fit: ``resize`` or ``bottom_crop``.

    Returns:
        (H, W) bool mask and the (T, 2) vertices in original-image pixels.
    """
    box = crop_box(int(shape[0]), int(shape[1]), input_size, fit)  # type: ignore[arg-type]
    top, bottom, left, right = box
    poly = to_original(np.asarray(polyline, np.float64), input_size, box)
    region = method.render(torch.from_numpy(poly - [left, top])[None].double(), hard=True,
                           size=(bottom - top, right - left))[0]
    mask = np.zeros((int(shape[0]), int(shape[1])), bool)
    mask[top:bottom, left:right] = navigable(region.cpu().numpy())
    return mask, poly


def at_original_size(method, prob: np.ndarray, polyline: np.ndarray | None, shape: tuple[int, int],
                     input_size: tuple[int, int], fit: str) -> tuple[np.ndarray, np.ndarray | None]:
    """A prediction at the input size as the (H, W) = ``shape`` float32 probability of the original image.

    A polyline (from a method with ``renders_polyline``) is rendered there as the hard mask
    (:func:`render_original`, 0 / 1); otherwise ``prob`` is upsampled (:func:`to_label_size`).

    Returns:
        the probability map and the (T, 2) vertices in original-image pixels (None without a polyline).
    """
    if polyline is not None and method.renders_polyline:
        mask, poly = render_original(method, polyline, shape, input_size, fit)
        return mask.astype(np.float32), poly
    return to_label_size(prob, shape, input_size, fit), None


def _area_weights(n_in: int, n_out: int, device: torch.device) -> torch.Tensor:
    """(n_out, n_in) float64 weights of ``cv2.INTER_AREA`` shrinking n_in pixels to n_out: the overlap of
    output cell [i s, (i + 1) s) with input pixel [j, j + 1), over s = n_in / n_out."""
    scale = n_in / n_out
    edges = torch.arange(n_out + 1, dtype=torch.float64, device=device) * scale
    j = torch.arange(n_in, dtype=torch.float64, device=device)[None]
    overlap = torch.minimum(edges[1:, None], j + 1) - torch.maximum(edges[:-1, None], j)
    return overlap.clamp_(min=0.0) / scale


def area_resize(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, C, H, W) float in [0, 1] -> (B, C, h, w) as ``cv2.resize(uint8, INTER_AREA) / 255``.

    Exact area weights along each shrunk axis (matches OpenCV to the 8-bit level; measured on the real
    KITTI frame: identical at 96x320), bilinear along an enlarged one; rounded to multiples of 1/255 like
    the 8-bit images the networks were trained on.
    """
    (h_in, w_in), (h, w) = image.shape[-2:], size
    x = image.double()
    if h <= h_in:
        x = torch.einsum("oh,bchw->bcow", _area_weights(h_in, h, x.device), x)
    if w <= w_in:
        x = torch.einsum("pw,bchw->bchp", _area_weights(w_in, w, x.device), x)
    if x.shape[-2:] != (h, w):
        x = F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)
    return (torch.round(x.clamp(0.0, 1.0) * 255.0) / 255.0).float()
