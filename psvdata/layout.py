"""The one prepared layout that every dataset is converted to, and its numpy readers.

Decision (data-spec section 6)::

    <prepared>/
      manifest.json                    counts, parameters used, software version, skipped frames
      index.csv                        one row per frame (columns: INDEX_COLUMNS)
      <split>/rgb/<frame>.png          8-bit RGB, as in the raw image
      <split>/depth/<frame>.png        uint16 depth actually used for the normals, metres = v / 256
                                       (the KITTI depth-benchmark convention), 0 = no depth
      <split>/normals/<frame>.npy      float32 (3, H, W) unit normals in camera axes, lossless
      <split>/label/<frame>.png        uint8 1 navigable / 0 not / 255 ignore; absent when unlabelled
      <split>/calib/<frame>.json       {"K": 3x3, optional "P2", "R0_rect", "Tr_velo_to_cam",
                                        "Tr_cam_to_road" (3x4 each, KITTI), "camera_height_m",
                                        "camera_pitch_rad"}

``<split>`` is ``train``, ``test`` (KITTI: a seeded split of the raw training frames; Cityscapes:
``val``; ORFD: ``testing``), ``val`` (ORFD ``validation``) or ``benchmark`` (KITTI's unlabelled
testing frames). ``<frame>`` is unique within a split (KITTI ``um_000000``, Cityscapes
``aachen_000000_000019``, ORFD ``<sequence>_<timestamp>``, INDOOR ``<sequence>_<stem>``).
Paths inside ``index.csv`` are relative to ``<prepared>``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from psvdata.errors import DataError
from psvdata.io import missing_reason, read_json, read_png, read_png_u16
from psvdata.labels import IGNORE, NAVIGABLE, NON_NAVIGABLE

INDEX_FILE = "index.csv"
PARTIAL_INDEX_FILE = "index.partial.csv"  # frames finished by an unfinished conversion (resume only)
MANIFEST_FILE = "manifest.json"
DEPTH_SCALE = 256.0  # prepared depth PNG: metres = value / DEPTH_SCALE
MODALITIES = ("rgb", "depth", "normals", "label", "calib")
LABEL_VALUES = (NON_NAVIGABLE, NAVIGABLE, IGNORE)  # the only values of a prepared label PNG
EXTENSIONS = {"rgb": ".png", "depth": ".png", "normals": ".npy", "label": ".png", "calib": ".json"}
INDEX_COLUMNS = (
    "frame", "split", "category", "sequence", "has_label", "height", "width",
    "fx", "fy", "cx", "cy", "rgb", "depth", "normals", "label", "calib",
    "src_image", "src_depth", "src_label", "src_calib",
)


def frame_path(split: str, modality: str, frame: str) -> str:
    """Relative path of one modality of one frame inside a prepared folder."""
    if modality not in EXTENSIONS:
        raise ValueError(f"unknown modality {modality!r}; expected one of {MODALITIES}")
    return f"{split}/{modality}/{frame}{EXTENSIONS[modality]}"


def load_index(root: str | Path, split: str | None = None) -> pd.DataFrame:
    """Read ``index.csv`` of a prepared folder, optionally keeping one split (sorted by frame)."""
    root = Path(root)
    path = root / INDEX_FILE
    if not path.is_file():
        found = "no index file"
        if (root / PARTIAL_INDEX_FILE).is_file():
            found += (f" but {PARTIAL_INDEX_FILE}: the last conversion did not finish (it failed, was interrupted "
                      f"or is still running; see {MANIFEST_FILE}); rerun `psvdata convert` to resume")
        raise DataError(path, f"a prepared dataset folder with {INDEX_FILE} (run `psvdata convert`)", found)
    index = pd.read_csv(path, dtype={"frame": str, "category": str, "sequence": str}, keep_default_na=False)
    missing = [c for c in INDEX_COLUMNS if c not in index.columns]
    if missing:
        raise DataError(path, f"columns {list(INDEX_COLUMNS)}", f"missing {missing}")
    if split is not None:
        if split not in set(index["split"]):
            raise DataError(path, f"frames in split {split!r}", f"splits {sorted(set(index['split']))}")
        index = index[index["split"] == split]
    return index.sort_values(["split", "frame"]).reset_index(drop=True)


def load_manifest(root: str | Path) -> dict[str, Any]:
    """Read ``manifest.json`` of a prepared folder."""
    return read_json(Path(root) / MANIFEST_FILE)


def read_normals(path: str | Path, shape: tuple[int, int, int]) -> np.ndarray:
    """A float32 normals ``.npy`` of ``shape`` = (3, H, W).

    Raises:
        DataError: naming the file when it is missing, truncated or not a numpy array, of another dtype or
            shape, or holds NaN / infinite values (decision: a prepared normal is never non-finite, ``psvdata
            convert`` writes (0, 0, -1) where there is none, so a non-finite one means a damaged file; it
            would blank the whole frame in the resize).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "a normals .npy file", missing_reason(path))
    try:
        normals = np.load(path)
    except (OSError, ValueError, EOFError) as exc:  # truncated data, a damaged header, not a .npy file
        raise DataError(path, "a complete numpy .npy file of normals", f"a file numpy cannot read ({exc})",
                        "the file is truncated or damaged; rerun `psvdata convert`") from exc
    if normals.shape != tuple(shape) or normals.dtype != np.float32:
        raise DataError(path, f"float32 normals of shape {tuple(shape)}", f"{normals.dtype} {normals.shape}")
    bad = ~np.isfinite(normals)
    if bad.any():
        raise DataError(path, "finite normals", f"{int(bad.sum())} NaN or infinite values of {normals.size}",
                        "the file is damaged; rerun `psvdata convert`")
    return normals


@dataclass(frozen=True)
class PreparedFrame:
    """One frame of a prepared folder, loaded lazily; arrays in numpy.

    Attributes:
        root: the prepared folder.
        row: its row of ``index.csv`` as a dict.
    """

    root: Path
    row: dict[str, Any]

    @property
    def frame(self) -> str:
        return str(self.row["frame"])

    @property
    def has_label(self) -> bool:
        return bool(self.row["has_label"])

    def rgb(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""
        return read_png(self.root / self.row["rgb"], mode="rgb")

    def depth(self) -> np.ndarray:
        """(H, W) float32 metres, 0 = no depth."""
        return read_png_u16(self.root / self.row["depth"]).astype(np.float32) / DEPTH_SCALE

    def normals(self) -> np.ndarray:
        """(3, H, W) float32 unit normals (camera axes: x right, y down, z forward); see :func:`read_normals`."""
        return read_normals(self.root / self.row["normals"], (3, int(self.row["height"]), int(self.row["width"])))

    def label(self) -> np.ndarray:
        """(H, W) uint8 label 1 / 0 / 255; error if the frame has none or the PNG holds any other value."""
        if not self.has_label:
            raise DataError(self.root / INDEX_FILE, f"a label for frame {self.frame}",
                            "has_label = False", "this split carries no ground truth")
        return read_label(self.root / self.row["label"])

    def calib(self) -> dict[str, np.ndarray]:
        """Camera matrices of the frame: ``K`` (3, 3) always; KITTI adds P2, R0_rect, Tr_* ."""
        raw = read_json(self.root / self.row["calib"])
        return {k: np.asarray(v, dtype=np.float64) if isinstance(v, list) else v for k, v in raw.items()}


def read_label(path: Path, hint: str = "a prepared label is written by `psvdata convert`; rerun it") -> np.ndarray:
    """(H, W) uint8 label PNG of the prepared layout (1 / 0 / 255); any other value is an error naming ``path``
    and the values found (``hint``: where such a file comes from)."""
    label = read_png(path, mode="gray")
    counts = np.bincount(label.ravel(), minlength=256)
    counts[list(LABEL_VALUES)] = 0
    if counts.any():
        found = ", ".join(f"{v} x {counts[v]}" for v in np.flatnonzero(counts)[:8])
        raise DataError(path, "label values 0 (not navigable), 1 (navigable), 255 (ignore)",
                        f"values {found} ({int(counts.sum())} of {label.size} pixels)", hint)
    return label


def prepared_frames(root: str | Path, split: str | None = None) -> list[PreparedFrame]:
    """All frames of a prepared folder (one split or all), sorted by split then frame."""
    root = Path(root)
    return [PreparedFrame(root, row) for row in load_index(root, split).to_dict("records")]
