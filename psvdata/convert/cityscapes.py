"""Cityscapes conversion: disparity -> depth (``disparity_to_depth``), SNE normals, road from ``gtFine``.

Splits (prepared <- raw): ``train`` <- train, ``test`` <- val (raw test has no usable GT and is not
converted).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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
from psvdata.errors import ConfigError
from psvdata.labels import UnknownLabels
from psvdata.readers.base import check_same_size
from psvdata.readers.cityscapes import Cityscapes


@dataclass(frozen=True)
class CityscapesConvertConfig:
    """Cityscapes conversion.

    Attributes:
        cities: cities converted (empty: all).
        max_depth: depths beyond this (metres; tiny disparities) are dropped to 0 = invalid.
        ignore_void: label ids 0-3 (unlabeled, ego vehicle, rectification border, out of roi) -> 255
            (default on, **decision**: the official Cityscapes evaluation ignores them, and the ego
            vehicle's hood, which the polyline's bottom anchors must cover, would otherwise count as
            non-navigable).
        horizon_mask: SNE horizon mask (off: it is KITTI-specific).
        unknown_labels: a label id outside the Cityscapes table is an ``error``, or ``ignore`` (255).
    """

    cities: tuple[str, ...] = ()
    max_depth: float = 80.0
    ignore_void: bool = True
    horizon_mask: bool = False
    unknown_labels: UnknownLabels = "error"
    jobs: int = 1
    on_error: OnError = "fail"

    def __post_init__(self) -> None:
        if self.max_depth <= 0:
            raise ConfigError(f"convert.cityscapes.max_depth must be > 0, got {self.max_depth}")
        check_run(self)


def open_reader(root: Path, config: CityscapesConvertConfig) -> Cityscapes:
    """The Cityscapes reader of ``root`` keeping the configured cities (all when empty)."""
    return Cityscapes(root, cities=config.cities or None)


def plan(reader: Cityscapes, config: CityscapesConvertConfig) -> list[FrameJob]:
    """``train`` -> train, ``val`` -> test, all labelled."""
    return [FrameJob(f, "train", True) for f in reader.frames("train")] + [
        FrameJob(f, "test", True) for f in reader.frames("val")]


def compute(job: FrameJob, cfg: CityscapesConvertConfig, with_normals: bool) -> PreparedArrays:
    """One Cityscapes frame in memory: depth from disparity, normals, road label, K and camera pose."""
    from psvdata.geometry.disparity import disparity_to_depth

    f = job.frame
    rgb = f.image()
    cam = f.camera(rgb.shape)
    disparity = f.disparity()
    check_same_size(f.disparity_path, disparity.shape, rgb.shape, "disparity map")
    depth = check_depth(disparity_to_depth(disparity, cam.baseline, cam.fx, max_depth=cfg.max_depth), f.disparity_path)
    label = f.label(rgb.shape, ignore_void=cfg.ignore_void, unknown=cfg.unknown_labels) if job.labelled else None
    calib = {"K": as_matrix(cam.K), "camera_height_m": cam.z, "camera_pitch_rad": cam.pitch}
    return PreparedArrays(rgb, depth, normals_if(depth, cam.K, cfg.horizon_mask, with_normals), label, calib,
                          {"depth": f.disparity_path, "label": f.gt_path, "calib": f.camera_path})


def required(job: FrameJob, config: CityscapesConvertConfig) -> dict[str, Path]:
    """Disparity, camera json and, when labelled, the gtFine label ids."""
    f = job.frame
    return {"disparity": f.disparity_path, "camera json": f.camera_path} | (
        {"gtFine labelIds": f.gt_path} if job.labelled else {})


CONVERTER = DatasetConverter("cityscapes", CityscapesConvertConfig, open_reader, plan, compute, required)
