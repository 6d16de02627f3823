"""KITTI road conversion: depth from the velodyne scan (projected with ``lidar_to_depth``, then densified)
or SNE-RoadSeg's ``depth_u16``, SNE normals with the KITTI horizon mask, the road GT as label.

Splits (prepared <- raw): ``train`` / ``test`` <- a seeded split of ``training`` that is stratified per
category: for each category the frames (sorted by name) are permuted by ``np.random.default_rng([split_seed,
crc32(category)])`` and the first ``floor(test_fraction * n_category + 0.5)`` go to ``test``. A category's
split thus depends only on its own frames and the seed, not on the other categories kept. ``benchmark`` <-
``testing`` (no GT) when ``include_testing``. With ``require_gt: false`` a ``training`` frame without its
road GT is converted unlabelled into ``train`` (**decision**: ``test`` is drawn from the labelled frames
only, so unlabelled frames never change which frames are scored).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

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
from psvdata.errors import ConfigError, DataError
from psvdata.io import missing_reason
from psvdata.labels import UnknownLabels
from psvdata.readers.base import RawFrame, check_same_size
from psvdata.readers.kitti import DEPTH_SOURCES, KittiRoad, depth_source_of


@dataclass(frozen=True)
class KittiConvertConfig:
    """KITTI road conversion.

    Attributes:
        categories: categories converted (paper: um, umm).
        test_fraction: share of each category's training frames put in ``test`` (see module docstring).
        split_seed: seed of the train/test split.
        depth_source: ``velodyne`` (scan projected + densified), ``depth_u16`` (metres = v / 1000, used as is)
            or ``auto``: per frame ``velodyne`` where its scan exists, else ``depth_u16``. Each frame's source
            is in its calib JSON (``depth_source``) and ``src_depth``; the manifest counts them
            (``depth_sources``).
        densify: densification of the projected scan (``linear`` | ``nearest`` | ``none``); velodyne only.
        horizon_mask: SNE's KITTI horizon mask (Y <= 0 -> invalid).
        include_testing: also convert ``testing`` (no GT) as split ``benchmark``.
        require_gt: a ``training`` frame without road GT is an error (default, as before); when False it is
            converted unlabelled into ``train`` (CLI ``--no-gt``; module docstring).
        unknown_labels: a GT colour outside the KITTI table is an ``error``, or ``ignore`` (255).
        jobs: worker processes. on_error: ``fail`` or ``skip`` a bad frame.
    """

    categories: tuple[str, ...] = ("um", "umm")
    test_fraction: float = 0.25
    split_seed: int = 0
    depth_source: Literal["velodyne", "depth_u16", "auto"] = "velodyne"
    densify: Literal["linear", "nearest", "none"] = "linear"
    horizon_mask: bool = True
    include_testing: bool = False
    require_gt: bool = True
    unknown_labels: UnknownLabels = "error"
    jobs: int = 1
    on_error: OnError = "fail"

    def __post_init__(self) -> None:
        if not 0.0 <= self.test_fraction <= 1.0:
            raise ConfigError(f"convert.kitti.test_fraction must be in [0, 1], got {self.test_fraction}")
        if not self.categories:
            raise ConfigError("convert.kitti.categories must name at least one category")
        check_run(self)


def open_reader(root: Path, config: KittiConvertConfig) -> KittiRoad:
    """The KITTI road reader of ``root`` keeping the configured categories."""
    return KittiRoad(root, categories=config.categories)


def _test_members(frames: list[RawFrame], fraction: float, seed: int) -> set[str]:
    test: set[str] = set()
    for cat in sorted({f.category for f in frames}):
        names = sorted(f.frame for f in frames if f.category == cat)
        rng = np.random.default_rng([seed, zlib.crc32(cat.encode())])
        order = rng.permutation(len(names))
        test |= {names[i] for i in order[: int(fraction * len(names) + 0.5)]}  # halves round up
    return test


def plan(reader: KittiRoad, config: KittiConvertConfig) -> list[FrameJob]:
    """``training`` -> train / test (stratified, seeded), ``testing`` -> benchmark (module docstring)."""
    training = reader.frames("training")
    has_gt = {f.frame: config.require_gt or f.has_gt for f in training}
    test = _test_members([f for f in training if has_gt[f.frame]], config.test_fraction, config.split_seed)
    jobs = [FrameJob(f, "test" if f.frame in test else "train", has_gt[f.frame]) for f in training]
    if config.include_testing:
        jobs += [FrameJob(f, "benchmark", False) for f in reader.frames("testing")]
    return jobs


def compute(job: FrameJob, cfg: KittiConvertConfig, with_normals: bool) -> PreparedArrays:
    """One KITTI frame in memory: depth from its source, normals, road label, calib with the camera pose."""
    f = job.frame
    rgb = f.image()
    h, w = rgb.shape[:2]
    calib = f.calib(rgb.shape)
    source = f.depth_source(cfg.depth_source)
    if source == "velodyne":
        from psvdata.geometry.densify import densify_depth
        from psvdata.geometry.projection import lidar_to_depth

        scan = f.scan()
        sparse = lidar_to_depth(scan, calib.P2, calib.R0_rect, calib.Tr_velo_to_cam, h, w)
        if not (sparse > 0).any():
            raise DataError(f.velodyne_path, f"a scan with points in front of the camera inside the {h}x{w} image",
                            f"{len(scan)} points, none projecting into the image (all behind the camera or outside)")
        depth, src_depth = densify_depth(sparse, method=cfg.densify), f.velodyne_path
    else:
        depth, src_depth = f.depth_u16(), f.depth_u16_path
        check_same_size(src_depth, depth.shape, rgb.shape, "depth_u16 map")
    check_depth(depth, src_depth)
    if job.labelled and not f.has_gt:
        raise DataError(f.gt_path, "the frame's road GT (convert.kitti.require_gt: true)", missing_reason(f.gt_path),
                        "training frames without GT: convert with --no-gt (require_gt: false) to keep them "
                        "unlabelled in train")
    label = f.label(rgb.shape, unknown=cfg.unknown_labels) if job.labelled else None
    K = calib.K
    out = {"K": as_matrix(K), "P2": as_matrix(calib.P2), "R0_rect": as_matrix(calib.R0_rect),
           "Tr_velo_to_cam": as_matrix(calib.Tr_velo_to_cam), "depth_source": source}
    pose = calib.camera_height_pitch()
    if pose is not None:
        out |= {"Tr_cam_to_road": as_matrix(calib.Tr_cam_to_road), "camera_height_m": pose[0],
                "camera_pitch_rad": pose[1]}
    return PreparedArrays(rgb, depth, normals_if(depth, K, cfg.horizon_mask, with_normals), label, out,
                          {"depth": src_depth, "label": f.gt_path if job.labelled else None, "calib": f.calib_path})


def required(job: FrameJob, config: KittiConvertConfig) -> dict[str, Path]:
    """Calib, the frame's depth source (scan or depth_u16) and, when labelled, the road GT."""
    f = job.frame
    need = {"calib": f.calib_path}
    need |= {"velodyne scan": f.velodyne_path} if f.depth_source(config.depth_source) == "velodyne" else {
        "depth_u16" + (" (or a velodyne scan)" if config.depth_source == "auto" else ""): f.depth_u16_path}
    return need | ({"road GT": f.gt_path} if job.labelled else {})


def manifest_extra(index: pd.DataFrame) -> dict[str, Any]:
    """Frames per depth source (``depth_source: auto`` mixes them)."""
    sources = [depth_source_of(src) for src in index["src_depth"]]
    return {"depth_sources": {s: sources.count(s) for s in DEPTH_SOURCES}}


CONVERTER = DatasetConverter("kitti", KittiConvertConfig, open_reader, plan, compute, required, manifest_extra)
