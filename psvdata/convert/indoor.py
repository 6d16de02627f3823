"""INDOOR conversion: depth = value / ``depth_scale`` of camera.json, SNE normals, no label.

Splits (prepared <- raw): ``train`` <- all sequences, unlabelled.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from psvdata.convert.frame import (
    DatasetConverter,
    FrameJob,
    OnError,
    PreparedArrays,
    as_matrix,
    check_depth,
    check_run,
    normals_if,
)
from psvdata.readers.base import check_same_size
from psvdata.readers.indoor import Indoor


@dataclass(frozen=True)
class IndoorConvertConfig:
    """INDOOR conversion (unlabelled; depth = value / ``depth_scale`` of camera.json)."""

    horizon_mask: bool = False
    jobs: int = 1
    on_error: OnError = "fail"

    def __post_init__(self) -> None:
        check_run(self)


def open_reader(root: Path, config: IndoorConvertConfig) -> Indoor:
    """The INDOOR reader of ``root``."""
    return Indoor(root)


def plan(reader: Indoor, config: IndoorConvertConfig) -> list[FrameJob]:
    """Every frame -> train, unlabelled."""
    return [FrameJob(f, "train", False) for f in reader.frames("all")]


def compute(job: FrameJob, cfg: IndoorConvertConfig, with_normals: bool) -> PreparedArrays:
    """One INDOOR frame in memory: scaled depth, normals, K and the optional camera pose."""
    f = job.frame
    rgb = f.image()
    cam = f.camera(rgb.shape)
    depth = f.depth(cam.depth_scale)
    check_same_size(f.depth_path, depth.shape, rgb.shape, "depth map")
    check_depth(depth, f.depth_path)
    calib: dict[str, Any] = {"K": as_matrix(cam.K)}
    if cam.camera_height_m is not None:
        calib["camera_height_m"] = cam.camera_height_m
    if cam.camera_pitch_rad is not None:
        calib["camera_pitch_rad"] = cam.camera_pitch_rad
    return PreparedArrays(rgb, depth, normals_if(depth, cam.K, cfg.horizon_mask, with_normals), None, calib,
                          {"depth": f.depth_path, "label": None, "calib": f.camera_path})


def required(job: FrameJob, config: IndoorConvertConfig) -> dict[str, Path]:
    """The depth PNG and the sequence's camera.json."""
    f = job.frame
    return {"depth": f.depth_path, "camera.json": f.camera_path}


CONVERTER = DatasetConverter("indoor", IndoorConvertConfig, open_reader, plan, compute, required)
