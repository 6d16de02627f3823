"""Torch datasets over a prepared folder (see ``psvdata.layout``) and the seeded label subsets.

Every sample is a dict of tensors at the training size (H, W):
    ``normals`` (3, H, W) float32 in [-1, 1] (:func:`resize_normals`: mean of the measured normals),
    ``rgb`` (3, H, W) float32 in [0, 1],
    ``label`` (H, W) int64 with 1 / 0 / 255 ignore (nearest resize; all 255 when unlabelled or when
    the frame is outside the labelled subset), ``has_label`` () bool, ``index`` () int64.
Frames are read by :class:`psvdata.layout.PreparedFrame`: a damaged normals file (truncated, non-finite) or a
label value outside 1 / 0 / 255 is a DataError naming the file, never a blank or mis-scored frame.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from psvdata.errors import ConfigError
from psvdata.labels import IGNORE
from psvdata.layout import PreparedFrame, prepared_frames
from psvnet.resample import Fit, crop_box, resize_normals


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
