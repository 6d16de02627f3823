"""What every dataset's conversion shares: the frame job, its arrays in memory, writing them, and the
:class:`DatasetConverter` record that each dataset module (``kitti``, ``cityscapes``, ``orfd``,
``indoor``) fills in for :mod:`psvdata.convert.registry`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from psvdata.errors import ConfigError, DataError
from psvdata.io import write_bytes, write_json, write_npy, write_png
from psvdata.layout import DEPTH_SCALE, frame_path
from psvdata.readers.base import RawFrame

OnError = Literal["fail", "skip"]


def check_run(config: Any) -> None:
    """ConfigError unless the run options of a convert config are valid (``jobs`` >= 1)."""
    if config.jobs < 1:
        raise ConfigError(f"jobs must be >= 1, got {config.jobs}")


@dataclass(frozen=True)
class FrameJob:
    """One raw frame and the prepared split it goes to."""

    frame: RawFrame
    split: str
    labelled: bool


@dataclass
class PreparedArrays:
    """One frame computed in memory: (H, W, 3) uint8 rgb, (H, W) float32 depth (m), (3, H, W) float32
    normals (None when not computed), (H, W) uint8 label or None, calib dict (JSON-ready), and the raw
    source paths by role."""

    rgb: np.ndarray
    depth: np.ndarray
    normals: np.ndarray | None
    label: np.ndarray | None
    calib: dict[str, Any]
    sources: dict[str, Path | None] = field(default_factory=dict)


@dataclass(frozen=True)
class DatasetConverter:
    """How one dataset is converted; each dataset module defines one as ``CONVERTER``.

    Attributes:
        name: the dataset (``psvdata convert NAME``, the ``convert.NAME`` section of params.yaml).
        config: its frozen convert config dataclass (fields ``horizon_mask``, ``jobs`` and ``on_error``
            at least).
        open_reader: ``(root, config) -> reader`` (:mod:`psvdata.readers`) opened with the config's
            reader options.
        plan: ``(reader, config) -> [FrameJob]``: every frame with its prepared split (any order).
        compute: ``(job, config, with_normals) -> PreparedArrays``: one frame in memory; DataError on bad
            input.
        required: ``(job, config) -> {role: path}``: the raw partner files conversion needs for the frame
            (what ``psvdata check`` reports missing).
        manifest_extra: ``(index) -> dict``: dataset-specific fields added to the manifest, from the index
            of the frames converted (None: none).
    """

    name: str
    config: type
    open_reader: Callable[[Path, Any], Any]
    plan: Callable[[Any, Any], list[FrameJob]]
    compute: Callable[[FrameJob, Any, bool], PreparedArrays]
    required: Callable[[FrameJob, Any], dict[str, Path]]
    manifest_extra: Callable[[pd.DataFrame], dict[str, Any]] | None = None


def check_depth(depth: np.ndarray, path: Path) -> np.ndarray:
    """``depth`` when it is finite with some positive pixels, else a DataError naming ``path``."""
    bad = ~np.isfinite(depth)
    if bad.any():
        raise DataError(path, "finite depth values", f"{int(bad.sum())} NaN or infinite depth pixels")
    if not (depth > 0).any():
        raise DataError(path, "some pixels with depth > 0", "an all-zero depth map")
    return depth


def normals_if(depth: np.ndarray, K: np.ndarray, horizon_mask: bool, wanted: bool) -> np.ndarray | None:
    """SNE normals (3, H, W) of ``depth`` with intrinsics ``K`` when ``wanted``, else None."""
    if not wanted:
        return None
    from psvdata.geometry.normals import sne_normals

    return sne_normals(depth, K, horizon_mask=horizon_mask)


def as_matrix(a: np.ndarray) -> list[list[float]]:
    """A 2-D array as nested lists of Python floats (JSON-ready)."""
    return [[float(x) for x in row] for row in np.asarray(a)]


def depth_to_png(depth: np.ndarray) -> np.ndarray:
    """(H, W) float32 metres -> uint16 ``round(depth * 256)`` clipped to 65535 (255.996 m)."""
    return np.clip(np.rint(depth.astype(np.float64) * DEPTH_SCALE), 0, 65535).astype(np.uint16)


def _is_rgb8_png(path: Path) -> bool:
    """True for a PNG whose IHDR says 8-bit truecolour without alpha (bit depth 8, colour type 2)."""
    with open(path, "rb") as f:
        head = f.read(26)
    return head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and head[24:26] == b"\x08\x02"


def rel_path(path: Path | None, root: Path) -> str:
    """``path`` relative to ``root`` (as given when outside it; ``""`` for None)."""
    if path is None:
        return ""
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        return str(path)


def output_paths(job: FrameJob) -> dict[str, str]:
    """The prepared files of ``job`` by modality, relative to the prepared folder."""
    mods = ("rgb", "depth", "normals", "calib") + (("label",) if job.labelled else ())
    return {m: frame_path(job.split, m, job.frame.frame) for m in mods}


def write_frame(out: Path, root: Path, job: FrameJob, arrays: PreparedArrays) -> dict[str, Any]:
    """Write one computed frame atomically (file by file) and return its ``index.csv`` row."""
    paths = output_paths(job)
    if arrays.label is None:
        paths.pop("label", None)
    if _is_rgb8_png(job.frame.image_path):  # already the prepared format: copy the bytes (no re-encoding)
        write_bytes(out / paths["rgb"], job.frame.image_path.read_bytes())
    else:
        write_png(out / paths["rgb"], arrays.rgb)
    write_png(out / paths["depth"], depth_to_png(arrays.depth))
    write_npy(out / paths["normals"], np.ascontiguousarray(arrays.normals, dtype=np.float32))
    if arrays.label is not None:
        write_png(out / paths["label"], arrays.label)
    write_json(out / paths["calib"], arrays.calib)
    K = np.asarray(arrays.calib["K"])
    f = job.frame
    return {
        "frame": f.frame, "split": job.split, "category": f.category, "sequence": f.sequence,
        "has_label": arrays.label is not None, "height": arrays.rgb.shape[0], "width": arrays.rgb.shape[1],
        "fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2],
        "rgb": paths["rgb"], "depth": paths["depth"], "normals": paths["normals"], "label": paths.get("label", ""),
        "calib": paths["calib"], "src_image": rel_path(f.image_path, root),
        "src_depth": rel_path(arrays.sources.get("depth"), root),
        "src_label": rel_path(arrays.sources.get("label"), root),
        "src_calib": rel_path(arrays.sources.get("calib"), root),
    }
