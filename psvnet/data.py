"""Torch datasets over a prepared folder (see ``psvdata.layout``) and the seeded label subsets.

Every sample is a dict of tensors at the training size (H, W):
    ``normals`` (3, H, W) float32 in [-1, 1] (:func:`resize_normals`: mean of the measured normals),
    ``rgb`` (3, H, W) float32 in [0, 1],
    ``label`` (H, W) int64 with 1 / 0 / 255 ignore (nearest resize; all 255 when unlabelled or when
    the frame is outside the labelled subset), ``has_label`` () bool, ``index`` () int64.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from psvdata.errors import ConfigError
from psvdata.labels import IGNORE
from psvdata.layout import PreparedFrame, prepared_frames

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


def labelled_subset(n_frames: int, fraction: float, seed: int) -> np.ndarray:
    """Indices (sorted) of the labelled training frames for a label fraction.

    Subsets are nested across fractions for one seed (the 1% subset lies inside the 30% subset):
    one seeded permutation, of which the first ``n = max(1, round(fraction * n_frames))`` are taken
    (none at fraction 0).
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"label fraction must be in [0, 1], got {fraction}")
    if fraction == 0.0 or n_frames == 0:
        return np.zeros(0, dtype=np.int64)
    n = min(n_frames, max(1, round(fraction * n_frames)))
    order = np.random.default_rng(seed).permutation(n_frames)
    return np.sort(order[:n])


def validation_subset(has_label: list[bool], fraction: float, seed: int) -> np.ndarray:
    """Indices (sorted) of the labelled training frames held out for validation.

    ``n = round(fraction * L)`` of the ``L`` labelled frames, at least 1 when ``fraction > 0`` and
    ``L >= 2``, and never all of them (one labelled frame stays for training); drawn by a seeded
    permutation independent of :func:`labelled_subset`'s (seed stream ``[seed, 1]``).
    """
    labelled = np.flatnonzero(np.asarray(has_label, bool))
    if fraction <= 0 or labelled.size < 2:
        return np.zeros(0, dtype=np.int64)
    n = min(labelled.size - 1, max(1, round(fraction * labelled.size)))
    order = np.random.default_rng([seed, 1]).permutation(labelled.size)
    return np.sort(labelled[order[:n]]).astype(np.int64)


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


def parse_splits(split: str) -> list[str]:
    """``"train,benchmark"`` -> ``["train", "benchmark"]``: one split name or several, comma-separated."""
    names = [s.strip() for s in str(split).split(",")]
    if not all(names) or len(set(names)) != len(names):
        raise ConfigError(f"split: expected one split name or several distinct comma-separated names "
                          f"(e.g. train,benchmark), got {split!r}")
    return names


class PreparedDataset(Dataset):
    """Frames of one or several splits of a prepared folder, resized to ``size`` = (H, W).

    Args:
        root: prepared folder (``psvdata convert --out``).
        split: ``train``, ``test``, ... or several comma-separated (``train,benchmark``): the frames of each
            split in that order (:func:`parse_splits`).
        size: network input size (H, W) in pixels.
        labelled: indices (into these frames) whose labels are exposed; None = all labelled frames.
        fit: how the image is brought to ``size`` (see :func:`crop_box`).
        cache: keep resized samples in memory after the first read (small demo sets).
    """

    def __init__(self, root: str | Path, split: str, size: tuple[int, int], *, labelled: np.ndarray | None = None,
                 fit: Fit = "resize", cache: bool = False) -> None:
        self.root = Path(root)
        self.split = split
        self.size = (int(size[0]), int(size[1]))
        self.frames: list[PreparedFrame] = [f for s in parse_splits(split) for f in prepared_frames(self.root, s)]
        self.labelled = None if labelled is None else set(int(i) for i in labelled)
        self.fit = fit
        self._cache: dict[int, dict[str, torch.Tensor]] | None = {} if cache else None

    def __len__(self) -> int:
        return len(self.frames)

    def exposes_label(self, i: int) -> bool:
        """True when frame ``i`` has a label and lies in the labelled subset."""
        return self.frames[i].has_label and (self.labelled is None or i in self.labelled)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if self._cache is not None and i in self._cache:
            return self._cache[i]
        frame = self.frames[i]
        h, w = self.size
        rgb = frame.rgb()
        top, bottom, left, right = crop_box(rgb.shape[0], rgb.shape[1], self.size, self.fit)
        rgb = cv2.resize(rgb[top:bottom, left:right], (w, h), interpolation=cv2.INTER_AREA)
        normals = resize_normals(frame.normals()[:, top:bottom, left:right], (h, w))
        has_label = self.exposes_label(i)
        if has_label:
            label = cv2.resize(frame.label()[top:bottom, left:right], (w, h), interpolation=cv2.INTER_NEAREST)
        else:
            label = np.full((h, w), IGNORE, np.uint8)
        sample = {
            "normals": torch.from_numpy(np.clip(normals, -1.0, 1.0)),
            "rgb": torch.from_numpy(rgb.transpose(2, 0, 1).astype(np.float32) / 255.0),
            "label": torch.from_numpy(label.astype(np.int64)),
            "has_label": torch.tensor(has_label),
            "index": torch.tensor(i, dtype=torch.int64),
        }
        if self._cache is not None:
            self._cache[i] = sample
        return sample
