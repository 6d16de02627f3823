"""``psvnet export kitti-benchmark``: a KITTI road benchmark submission from a checkpoint.

Every frame of a raw KITTI road split (``testing`` by default; categories um, umm and uu, the three the
benchmark scores) is read and converted in memory exactly as ``psvdata convert`` would (depth from the
velodyne scan or ``depth_u16``, SNE normals; by default with the conversion parameters the checkpoint
recorded for its training data), predicted with :class:`psvnet.Predictor`, and written as::

    <out>/bev/<cat>_road_<idx>.png          the submission: uint8 confidence 0..255 (255 = road) in the
                                            devkit's bird's-eye view, 400 wide x 800 high (5 cm cells,
                                            X -10..10 m, Z 6..46 m, row 0 far), via psvnet.export.bev
    <out>/perspective/<cat>_road_<idx>.png  the same confidence in the image, at the image's size
    <out>/kitti_road_bev.zip                the bev/ files at the archive root: the file to upload
    <out>/submission.json                   checkpoint, frames, conversion and layout

File names follow the devkit (``evaluateRoad.py`` reads ``<gt stem>.png`` with ``cv2.imread(f, 0)`` and
divides by 255): the frame ``um_000000`` is submitted as ``um_road_000000.png``. PSV-Net's default head
renders a hard polyline region (confidence 0 or 255), as ``psvnet evaluate`` scores it; other heads and
methods write their probability, ``round(255 p)``.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from tqdm import tqdm

from psvdata.config import to_dict
from psvdata.convert import FrameJob, KittiConvertConfig, compute_frame
from psvdata.errors import DataError
from psvdata.geometry.bev import to_bev
from psvdata.io import atomic_path, write_json, write_png
from psvdata.labels import KITTI_CATEGORIES
from psvdata.readers.kitti import KittiRoad
from psvnet.api import Predictor
from psvnet.export.bev import devkit_pixel_map
from psvnet.metrics import quantise

BEV_DIR = "bev"
PERSPECTIVE_DIR = "perspective"
ZIP_NAME = "kitti_road_bev.zip"
SUMMARY_NAME = "submission.json"
CONVERT_KEYS = ("depth_source", "densify", "horizon_mask")  # what a checkpoint's data record supplies


@dataclass(frozen=True)
class KittiBenchmarkConfig:
    """What to export.

    Attributes:
        split: raw split (``testing`` for a submission; ``training`` to check against the GT locally).
        categories: categories exported (the benchmark scores um, umm and uu).
        depth_source, densify, horizon_mask: conversion (see :class:`psvdata.convert.KittiConvertConfig`);
            None = as recorded in the checkpoint's data record (else velodyne, linear, on).
        head, fit, device: inference (see :class:`psvnet.Predictor`).
        zip: also write ``kitti_road_bev.zip``.
    """

    split: Literal["testing", "training"] = "testing"
    categories: tuple[str, ...] = KITTI_CATEGORIES
    depth_source: Literal["velodyne", "depth_u16"] | None = None
    densify: Literal["linear", "nearest", "none"] | None = None
    horizon_mask: bool | None = None
    head: str | None = None
    fit: Literal["resize", "bottom_crop"] = "resize"
    device: str = "cpu"
    zip: bool = True


@dataclass(frozen=True)
class KittiBenchmarkResult:
    """What :func:`export_kitti_benchmark` wrote: submission names (sorted), folders and the zip (or None)."""

    out: Path
    names: list[str]
    bev_dir: Path
    perspective_dir: Path
    zip_path: Path | None


def submission_name(frame: str) -> str:
    """``um_000000`` -> ``um_road_000000.png`` (the devkit's ground-truth stem + ``.png``)."""
    cat, _, idx = frame.partition("_")
    if cat not in KITTI_CATEGORIES or not idx:
        raise ValueError(f"KITTI road frame names are <cat>_<idx> with cat in {KITTI_CATEGORIES}, got {frame!r}")
    return f"{cat}_road_{idx}.png"


def bev_confidence(confidence: np.ndarray, calib: dict[str, Any]) -> np.ndarray:
    """(H, W) uint8 perspective confidence -> (800, 400) uint8 BEV (devkit lookup; 0 outside the image).

    Args:
        calib: ``P2``, ``R0_rect``, ``Tr_cam_to_road`` (arrays or nested lists).
    """
    pixel_map = devkit_pixel_map(np.asarray(calib["P2"]), np.asarray(calib["R0_rect"]),
                                 np.asarray(calib["Tr_cam_to_road"]), *confidence.shape[:2])
    return to_bev(confidence, pixel_map, fill=0)


def _convert_config(config: KittiBenchmarkConfig, ckpt_data: dict[str, Any] | None) -> KittiConvertConfig:
    recorded = (ckpt_data or {}).get("convert") or {}
    values = {k: getattr(config, k) if getattr(config, k) is not None else recorded.get(k) for k in CONVERT_KEYS}
    defaults = KittiConvertConfig()
    return replace(defaults, categories=tuple(config.categories),
                   **{k: v if v is not None else getattr(defaults, k) for k, v in values.items()})


def export_kitti_benchmark(checkpoint: str | Path, root: str | Path, out: str | Path,
                           config: KittiBenchmarkConfig = KittiBenchmarkConfig()) -> KittiBenchmarkResult:
    """Predict every frame of ``root/<split>`` and write the submission (module docstring).

    Args:
        checkpoint: ``model.pt`` of ``psvnet train``.
        root: raw KITTI road tree (``<root>/testing/{image_2,calib,velodyne or depth_u16}``).
        out: output folder.

    Raises:
        DataError: no frame of the categories in the split, a frame without ``Tr_cam_to_road`` or any
            file that ``psvdata convert`` would reject (naming the file).
    """
    out = Path(out)
    predictor = Predictor.from_checkpoint(checkpoint, config.device, head=config.head, fit=config.fit,
                                          horizon_mask=config.horizon_mask)
    convert = replace(_convert_config(config, predictor.metadata.get("data")), horizon_mask=predictor.horizon_mask)
    reader = KittiRoad(root, categories=tuple(config.categories))
    frames = reader.frames(config.split)
    if not frames:
        raise DataError(Path(root) / config.split / "image_2", f"{config.split} frames of categories "
                        f"{list(config.categories)}", "none", "point --root at the KITTI road tree holding testing/")
    names = []
    for frame in tqdm(frames, desc=f"kitti-benchmark {config.split}", unit="frame"):
        arrays = compute_frame("kitti", FrameJob(frame, "benchmark", False), convert)
        if "Tr_cam_to_road" not in arrays.calib:
            raise DataError(frame.calib_path, "a road calib file with Tr_cam_to_road (the BEV needs it)", "none")
        normals = torch.from_numpy(arrays.normals)[None]
        rgb = torch.from_numpy(arrays.rgb.transpose(2, 0, 1).copy())[None].float() / 255.0
        prob, _ = predictor.predict_normals(normals, rgb if predictor.needs_rgb else None)
        confidence = quantise(prob[0].cpu().numpy())
        name = submission_name(frame.frame)
        write_png(out / PERSPECTIVE_DIR / name, confidence)
        write_png(out / BEV_DIR / name, bev_confidence(confidence, arrays.calib))
        names.append(name)
    zip_path = None
    if config.zip:
        zip_path = out / ZIP_NAME
        with atomic_path(zip_path, suffix=".zip.tmp") as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for name in names:
                zf.write(out / BEV_DIR / name, arcname=name)
    write_json(out / SUMMARY_NAME, {
        "checkpoint": str(checkpoint), "root": str(root), "split": config.split, "frames": len(names),
        "files": names, "config": to_dict(config), "convert": to_dict(convert),
        "bev": {"width": 400, "height": 800, "resolution_m": 0.05, "x_range_m": [-10, 10], "z_range_m": [6, 46],
                "lookup": "KITTI road devkit transform2BEV (psvnet.export.bev)"},
        "values": "uint8 confidence 0..255 (255 = road)",
    })
    print(f"kitti-benchmark: {len(names)} frames of {root}/{config.split} -> {out / BEV_DIR}"
          + (f", {zip_path}" if zip_path else ""))
    return KittiBenchmarkResult(out, names, out / BEV_DIR, out / PERSPECTIVE_DIR, zip_path)
