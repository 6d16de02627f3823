"""``psvdata convert``: a raw dataset -> the one prepared layout of :mod:`psvdata.layout`.

Per frame: read the raw files (:mod:`psvdata.readers`), compute the depth used (KITTI: the velodyne
scan projected with ``lidar_to_depth`` then densified, or SNE-RoadSeg's ``depth_u16``; Cityscapes:
disparity -> depth; ORFD: ``dense_depth``; INDOOR: depth / ``depth_scale``), SNE normals from that
depth (``horizon_mask`` on for KITTI only), the label (1 / 0 / 255), and write them atomically.

Splits (prepared <- raw):
    KITTI: ``train`` / ``test`` <- a seeded split of ``training`` that is stratified per category: for
    each category the frames (sorted by name) are permuted by ``np.random.default_rng([split_seed,
    crc32(category)])`` and the first ``floor(test_fraction * n_category + 0.5)`` go to ``test``. A
    category's split thus depends only on its own frames and the seed, not on the other categories
    kept. ``benchmark`` <- ``testing`` (no GT) when ``include_testing``. With ``require_gt: false`` a
    ``training`` frame without its road GT is converted unlabelled into ``train`` (**decision**: ``test``
    is drawn from the labelled frames only, so unlabelled frames never change which frames are scored).
    Cityscapes: ``train`` <- train, ``test`` <- val (raw test has no usable GT and is not converted).
    ORFD: ``train`` <- training, ``val`` <- validation, ``test`` <- testing (a flat folder -> ``test``).
    INDOOR: ``train`` <- all sequences, unlabelled.

Re-runs (decision): each converted frame gets a record ``records/<split>/<frame>.json`` (written after
its files) holding the run's *fingerprint* (a hash of dataset, raw root, software version and
``parameters``: the resolved config without the run options ``jobs`` / ``on_error``, which do not change
outputs), the SHA-256 of every raw file the frame is made of, and its ``index.csv`` row. A frame is *up
to date*, and neither read nor written, when its record has this run's fingerprint, the same source
contents (modification times are not trusted: ``cp -p`` or unzip restore old ones) and every output file
exists. A run first writes ``manifest.json`` with ``status: "running"`` and removes ``index.csv``; the
index is written at the end from the records of this run's fingerprint only, so it never describes files
written under other parameters. After a complete run, files under ``<split>/<modality>/`` and
``records/<split>/`` that the new index does not list (frames of other parameters, skipped frames,
leftovers of an interrupted run) are removed.

Failures: every frame is computed fully in memory before its first file is written, and each file is
written atomically. With ``on_error="fail"`` the first bad frame stops the run (frames already started
finish): the frames finished are listed in ``index.partial.csv`` (a rerun reuses them through their
records) while ``index.csv`` stays absent, so nothing downstream can load the folder as complete
(manifest ``status: "failed"`` with the error), and the error is raised; with ``on_error="skip"``
the frame is left out and recorded under ``skipped`` with its error text. SIGINT / SIGTERM stop the
workers at once (status ``"interrupted"``, same partial index) and raise :class:`ConvertInterrupted`;
workers also exit by themselves when the parent dies (kill -9), so no process outlives a run. A run
that does not complete removes the outputs of the frames it was to redo and did not finish.

Paths in ``index.csv``: prepared files relative to the prepared folder, ``src_*`` relative to the raw
root (recorded in the manifest), ``""`` where a frame has no such file.

Many machines (decision): ``shard=(I, N)`` converts every N-th planned frame starting at the I-th (the
plan is sorted, so the shards are disjoint, cover the dataset and do not depend on where they run) into
its own complete prepared folder ``OUT/shards/IIII-of-NNNN`` (manifest, index, records: everything above
holds per shard, resume included). ``merge=True`` then hard-links (copies across file systems) the frames
and records of all N shards into ``OUT`` and finishes as a run in which every frame must already be up to
date: a missing shard, one that did not complete, or frames converted with other parameters or another
raw root are an error, so the merged index is exactly that of one run on one machine. Every shard must
see the raw tree under the same path (it is part of the fingerprint).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import sys
import threading
import zlib
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import closing, contextmanager
from dataclasses import dataclass, field
from functools import partial
from multiprocessing import get_context
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from tqdm import tqdm

from psvdata import __version__
from psvdata.config import build_config, to_dict
from psvdata.errors import ConfigError, DataError
from psvdata.io import ensure_dir, missing_reason, write_bytes, write_json, write_npy, write_png, write_text
from psvdata.labels import UnknownLabels
from psvdata.layout import (
    DEPTH_SCALE,
    INDEX_COLUMNS,
    INDEX_FILE,
    MANIFEST_FILE,
    MODALITIES,
    PARTIAL_INDEX_FILE,
    frame_path,
)
from psvdata.readers import DATASETS, get_reader
from psvdata.readers.base import RawFrame, check_same_size
from psvdata.readers.kitti import DEPTH_SOURCES, depth_source_of

OnError = Literal["fail", "skip"]
RUN_KEYS = ("jobs", "on_error")  # run options: recorded in the manifest, do not affect outputs
PREPARED_SPLITS = ("train", "val", "test", "benchmark")
RECORDS_DIR = "records"  # <prepared>/records/<split>/<frame>.json: fingerprint, source hashes, index row
SHARDS_DIR = "shards"  # <prepared>/shards/IIII-of-NNNN/: the prepared folder of one shard (``--shard I/N``)


def _check_run(config: Any) -> None:
    if config.jobs < 1:
        raise ConfigError(f"jobs must be >= 1, got {config.jobs}")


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
        _check_run(self)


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
        _check_run(self)


@dataclass(frozen=True)
class OrfdConvertConfig:
    """ORFD conversion (depth from ``dense_depth``).

    Attributes:
        ignore_sky: GT 128 (sky, "unreachable") -> 255 instead of non-navigable.
        require_gt: a frame without ``gt_image`` is an error; when False it is converted unlabelled
            (CLI ``--no-gt``).
        unknown_labels: a GT value other than 255 / 0 / 128 is an ``error``, or ``ignore`` (255).
    """

    ignore_sky: bool = False
    require_gt: bool = True
    horizon_mask: bool = False
    unknown_labels: UnknownLabels = "error"
    jobs: int = 1
    on_error: OnError = "fail"

    def __post_init__(self) -> None:
        _check_run(self)


@dataclass(frozen=True)
class IndoorConvertConfig:
    """INDOOR conversion (unlabelled; depth = value / ``depth_scale`` of camera.json)."""

    horizon_mask: bool = False
    jobs: int = 1
    on_error: OnError = "fail"

    def __post_init__(self) -> None:
        _check_run(self)


CONFIGS: dict[str, type] = {
    "kitti": KittiConvertConfig, "cityscapes": CityscapesConvertConfig,
    "orfd": OrfdConvertConfig, "indoor": IndoorConvertConfig,
}


def make_config(dataset: str, values: dict[str, Any] | None = None) -> Any:
    """The frozen convert config of ``dataset`` from a ``convert.<dataset>`` mapping (unknown keys rejected)."""
    if dataset not in CONFIGS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {list(DATASETS)}")
    return build_config(CONFIGS[dataset], dict(values or {}), where=f"convert.{dataset}")


def make_reader(dataset: str, root: str | Path, config: Any) -> Any:
    """The reader of ``dataset`` opened with the reader options of ``config``."""
    cls = get_reader(dataset)
    if dataset == "kitti":
        return cls(root, categories=config.categories)
    if dataset == "cityscapes":
        return cls(root, cities=config.cities or None)
    return cls(root)


@dataclass(frozen=True)
class FrameJob:
    """One raw frame and the prepared split it goes to."""

    frame: RawFrame
    split: str
    labelled: bool


def _kitti_test_members(frames: list[RawFrame], fraction: float, seed: int) -> set[str]:
    test: set[str] = set()
    for cat in sorted({f.category for f in frames}):
        names = sorted(f.frame for f in frames if f.category == cat)
        rng = np.random.default_rng([seed, zlib.crc32(cat.encode())])
        order = rng.permutation(len(names))
        test |= {names[i] for i in order[: int(fraction * len(names) + 0.5)]}  # halves round up
    return test


def plan(dataset: str, reader: Any, config: Any) -> list[FrameJob]:
    """Every frame to convert with its prepared split, sorted by split then frame (see module docstring)."""
    jobs: list[FrameJob] = []
    if dataset == "kitti":
        training = reader.frames("training")
        has_gt = {f.frame: config.require_gt or f.has_gt for f in training}
        test = _kitti_test_members([f for f in training if has_gt[f.frame]], config.test_fraction, config.split_seed)
        jobs += [FrameJob(f, "test" if f.frame in test else "train", has_gt[f.frame]) for f in training]
        if config.include_testing:
            jobs += [FrameJob(f, "benchmark", False) for f in reader.frames("testing")]
    elif dataset == "cityscapes":
        jobs += [FrameJob(f, "train", True) for f in reader.frames("train")]
        jobs += [FrameJob(f, "test", True) for f in reader.frames("val")]
    elif dataset == "orfd":
        names = {"training": "train", "validation": "val", "testing": "test", "flat": "test"}
        for raw in reader.splits:
            for f in reader.frames(raw):
                labelled = config.require_gt or f.gt_path.is_file()
                jobs.append(FrameJob(f, names[raw], labelled))
    elif dataset == "indoor":
        jobs += [FrameJob(f, "train", False) for f in reader.frames("all")]
    else:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {list(DATASETS)}")
    return sorted(jobs, key=lambda j: (j.split, j.frame.frame))


def check_shard(shard: tuple[int, int]) -> tuple[int, int]:
    """``(I, N)`` as ints with ``1 <= I <= N``, else a ConfigError."""
    index, count = (int(v) for v in shard)
    if not 1 <= index <= count:
        raise ConfigError(f"shard: expected I/N with 1 <= I <= N, got {index}/{count}")
    return index, count


def shard_folder(out: Path, shard: tuple[int, int]) -> Path:
    """``OUT/shards/IIII-of-NNNN``: where shard I of N writes its prepared folder."""
    index, count = check_shard(shard)
    return out / SHARDS_DIR / f"{index:04d}-of-{count:04d}"


def link_shards(out: Path) -> int:
    """Hard-link (copy where linking fails) every file of the shard folders under ``out / SHARDS_DIR`` that
    belongs to a frame (``<split>/<modality>/`` and ``records/``) into ``out``; returns N.

    Raises:
        DataError: no shard folders, shards of different N, a shard of 1..N missing, or a shard whose
            manifest is not ``complete``.
    """
    root = out / SHARDS_DIR
    found = sorted(p.name for p in root.glob("*-of-*") if p.is_dir()) if root.is_dir() else []
    if not found:
        raise DataError(root, "the shard folders written by convert --shard I/N", "none",
                        "run every shard with the same --out first")
    counts = {int(name.split("-of-")[1]) for name in found}
    count = max(counts)
    expected = [shard_folder(out, (i, count)).name for i in range(1, count + 1)]
    if len(counts) != 1 or found != expected:
        missing = sorted(set(expected) - set(found))
        raise DataError(root, f"shards 1..{count} of {count}", str(found) + (f", missing {missing}" if missing else ""),
                        "run the missing shards (or remove the folders of another shard count)")
    for name in found:
        folder = root / name
        try:
            status = json.loads((folder / MANIFEST_FILE).read_text()).get("status")
        except (OSError, ValueError):
            status = "no readable manifest"
        if status != "complete":
            raise DataError(folder / MANIFEST_FILE, 'a shard with status "complete"', str(status),
                            "rerun that shard (it resumes) before merging")
        for path in sorted(folder.rglob("*")):
            if path.is_file() and path.parent != folder and not path.name.endswith(".tmp"):
                target = out / path.relative_to(folder)
                if target.is_file() and os.path.samefile(path, target):
                    continue  # linked by an earlier merge
                ensure_dir(target.parent)
                tmp = target.with_name(f".{target.name}.{os.getpid()}.link.tmp")
                tmp.unlink(missing_ok=True)
                try:
                    os.link(path, tmp)
                except OSError:
                    shutil.copyfile(path, tmp)
                os.replace(tmp, target)
    return count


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


def check_depth(depth: np.ndarray, path: Path) -> np.ndarray:
    """``depth`` when it is finite with some positive pixels, else a DataError naming ``path``."""
    bad = ~np.isfinite(depth)
    if bad.any():
        raise DataError(path, "finite depth values", f"{int(bad.sum())} NaN or infinite depth pixels")
    if not (depth > 0).any():
        raise DataError(path, "some pixels with depth > 0", "an all-zero depth map")
    return depth


def _normals(depth: np.ndarray, K: np.ndarray, horizon_mask: bool, wanted: bool) -> np.ndarray | None:
    if not wanted:
        return None
    from psvdata.geometry.normals import sne_normals

    return sne_normals(depth, K, horizon_mask=horizon_mask)


def _matrix(a: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(a)]


def _compute_kitti(job: FrameJob, cfg: KittiConvertConfig, with_normals: bool) -> PreparedArrays:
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
    out = {"K": _matrix(K), "P2": _matrix(calib.P2), "R0_rect": _matrix(calib.R0_rect),
           "Tr_velo_to_cam": _matrix(calib.Tr_velo_to_cam), "depth_source": source}
    pose = calib.camera_height_pitch()
    if pose is not None:
        out |= {"Tr_cam_to_road": _matrix(calib.Tr_cam_to_road), "camera_height_m": pose[0],
                "camera_pitch_rad": pose[1]}
    return PreparedArrays(rgb, depth, _normals(depth, K, cfg.horizon_mask, with_normals), label, out,
                          {"depth": src_depth, "label": f.gt_path if job.labelled else None, "calib": f.calib_path})


def _compute_cityscapes(job: FrameJob, cfg: CityscapesConvertConfig, with_normals: bool) -> PreparedArrays:
    from psvdata.geometry.disparity import disparity_to_depth

    f = job.frame
    rgb = f.image()
    cam = f.camera(rgb.shape)
    disparity = f.disparity()
    check_same_size(f.disparity_path, disparity.shape, rgb.shape, "disparity map")
    depth = check_depth(disparity_to_depth(disparity, cam.baseline, cam.fx, max_depth=cfg.max_depth), f.disparity_path)
    label = f.label(rgb.shape, ignore_void=cfg.ignore_void, unknown=cfg.unknown_labels) if job.labelled else None
    calib = {"K": _matrix(cam.K), "camera_height_m": cam.z, "camera_pitch_rad": cam.pitch}
    return PreparedArrays(rgb, depth, _normals(depth, cam.K, cfg.horizon_mask, with_normals), label, calib,
                          {"depth": f.disparity_path, "label": f.gt_path, "calib": f.camera_path})


def _compute_orfd(job: FrameJob, cfg: OrfdConvertConfig, with_normals: bool) -> PreparedArrays:
    f = job.frame
    rgb = f.image()
    calib = f.calib(rgb.shape)
    depth = f.depth()
    check_same_size(f.dense_depth_path, depth.shape, rgb.shape, "dense depth map")
    check_depth(depth, f.dense_depth_path)
    has_gt = job.labelled and (cfg.require_gt or f.gt_path.is_file())
    if has_gt and not f.gt_path.is_file():
        raise DataError(f.gt_path, "the frame's GT image (convert.orfd.require_gt: true)", missing_reason(f.gt_path),
                        "frames without GT: convert with --no-gt (require_gt: false) to keep them unlabelled")
    label = f.label(rgb.shape, ignore_sky=cfg.ignore_sky, unknown=cfg.unknown_labels) if has_gt else None
    normals = _normals(depth, calib.K, cfg.horizon_mask, with_normals)
    return PreparedArrays(rgb, depth, normals, label, {"K": _matrix(calib.K)},
                          {"depth": f.dense_depth_path, "label": f.gt_path if has_gt else None, "calib": f.calib_path})


def _compute_indoor(job: FrameJob, cfg: IndoorConvertConfig, with_normals: bool) -> PreparedArrays:
    f = job.frame
    rgb = f.image()
    cam = f.camera(rgb.shape)
    depth = f.depth(cam.depth_scale)
    check_same_size(f.depth_path, depth.shape, rgb.shape, "depth map")
    check_depth(depth, f.depth_path)
    calib: dict[str, Any] = {"K": _matrix(cam.K)}
    if cam.camera_height_m is not None:
        calib["camera_height_m"] = cam.camera_height_m
    if cam.camera_pitch_rad is not None:
        calib["camera_pitch_rad"] = cam.camera_pitch_rad
    return PreparedArrays(rgb, depth, _normals(depth, cam.K, cfg.horizon_mask, with_normals), None, calib,
                          {"depth": f.depth_path, "label": None, "calib": f.camera_path})


_COMPUTE = {"kitti": _compute_kitti, "cityscapes": _compute_cityscapes, "orfd": _compute_orfd,
            "indoor": _compute_indoor}


def compute_frame(dataset: str, job: FrameJob, config: Any, *, with_normals: bool = True) -> PreparedArrays:
    """Read and compute one frame in memory (no file written); DataError on bad input.

    Args:
        with_normals: False skips the SNE normals (``normals`` is None): what ``psvdata check`` validates.
    """
    return _COMPUTE[dataset](job, config, with_normals)


def depth_to_png(depth: np.ndarray) -> np.ndarray:
    """(H, W) float32 metres -> uint16 ``round(depth * 256)`` clipped to 65535 (255.996 m)."""
    return np.clip(np.rint(depth.astype(np.float64) * DEPTH_SCALE), 0, 65535).astype(np.uint16)


def _is_rgb8_png(path: Path) -> bool:
    """True for a PNG whose IHDR says 8-bit truecolour without alpha (bit depth 8, colour type 2)."""
    with open(path, "rb") as f:
        head = f.read(26)
    return head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and head[24:26] == b"\x08\x02"


def _rel(path: Path | None, root: Path) -> str:
    if path is None:
        return ""
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        return str(path)


def _output_paths(job: FrameJob) -> dict[str, str]:
    mods = ("rgb", "depth", "normals", "calib") + (("label",) if job.labelled else ())
    return {m: frame_path(job.split, m, job.frame.frame) for m in mods}


def write_frame(out: Path, root: Path, job: FrameJob, arrays: PreparedArrays) -> dict[str, Any]:
    """Write one computed frame atomically (file by file) and return its ``index.csv`` row."""
    paths = _output_paths(job)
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
        "calib": paths["calib"], "src_image": _rel(f.image_path, root),
        "src_depth": _rel(arrays.sources.get("depth"), root), "src_label": _rel(arrays.sources.get("label"), root),
        "src_calib": _rel(arrays.sources.get("calib"), root),
    }


def fingerprint(dataset: str, root: Path, params: dict[str, Any]) -> str:
    """Hex digest of everything that decides a frame's outputs besides its raw files: dataset, raw root,
    software version and the parameters (the resolved config without the run options)."""
    text = json.dumps({"dataset": dataset, "root": str(root), "psvdata_version": __version__, "parameters": params},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def source_hashes(frame: RawFrame, root: Path) -> dict[str, str]:
    """SHA-256 of every raw file the frame is made of, by path relative to ``root``."""
    out = {}
    for path in frame.sources():
        if not path.is_file():
            raise DataError(path, "a readable raw file", missing_reason(path))
        try:
            with open(path, "rb") as f:
                out[_rel(path, root)] = hashlib.file_digest(f, "sha256").hexdigest()
        except OSError as exc:
            raise DataError(path, "a raw file this user can read", exc.strerror or str(exc),
                            "check the file's permissions") from exc
    return out


def _record_path(out: Path, job: FrameJob) -> Path:
    return out / RECORDS_DIR / job.split / f"{job.frame.frame}.json"


def _record_row(out: Path, job: FrameJob, fp: str, sources: dict[str, str]) -> dict[str, Any] | None:
    """The index row of the frame's record when it is up to date (same fingerprint, same source contents,
    every output present), else None."""
    path = _record_path(out, job)
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("fingerprint") != fp or record.get("sources") != sources:
        return None
    row = record.get("row")
    if not isinstance(row, dict) or set(row) != set(INDEX_COLUMNS):
        return None
    if not all((out / row[m]).is_file() for m in MODALITIES if row[m]):
        return None
    return row


def _process(dataset: str, job: FrameJob, config: Any, root: Path, out: Path, fp: str,
             device: str | None = None) -> tuple[str, Any]:
    """Worker: convert one frame (SNE on ``device`` when given), then write its record; ("ok", row) or
    ("error", DataError fields) (DataError does not survive pickling)."""
    try:
        sources = source_hashes(job.frame, root)
        arrays = compute_frame(dataset, job, config, with_normals=device is None)
        if device is not None:
            import torch

            from psvdata.geometry.normals import sne_normals

            depth = torch.from_numpy(np.ascontiguousarray(arrays.depth, np.float32))[None, None].to(device)
            normals = sne_normals(depth, np.asarray(arrays.calib["K"]), horizon_mask=config.horizon_mask)
            arrays.normals = normals[0].cpu().numpy()
        row = write_frame(out, root, job, arrays)
        write_json(_record_path(out, job), {"fingerprint": fp, "sources": sources, "row": row})
        return "ok", row
    except DataError as exc:
        return "error", (str(exc.path), exc.expected, exc.found, exc.hint)
    except OSError as exc:
        return "error", (str(exc.filename or job.frame.image_path), "a readable input and a writable output",
                         exc.strerror or str(exc), "")


def _pool_context() -> Any:
    """Workers forked from a forkserver that has imported the converter and torch once (not plain fork:
    the parent may already run torch threads)."""
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload(["psvdata.convert", "psvdata.geometry.normals", "psvdata.geometry.densify"])
    return ctx


class _OrphanQuiet:
    """A worker's stderr that goes quiet once the parent is gone: after a kill -9 nobody reads it, and the
    worker's last words would be the traceback of sending its result into the closed pipe."""

    def __init__(self, stream: Any, parent_alive: Connection) -> None:
        self._stream, self._parent_alive = stream, parent_alive

    def write(self, text: str) -> int:
        return len(text) if self._parent_alive.poll() else self._stream.write(text)  # readable = EOF

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _init_worker(parent_alive: Connection) -> None:
    """One torch thread; SIGINT left to the parent (it stops the pool); exit as soon as the parent is gone
    (``parent_alive`` reads EOF when the parent dies, even by kill -9), so no worker outlives it."""
    import torch

    torch.set_num_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.stderr = _OrphanQuiet(sys.stderr, parent_alive)

    def watch() -> None:
        try:
            parent_alive.recv()
        except (EOFError, OSError):
            pass
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


class ConvertInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a conversion; the frames finished are in ``index.partial.csv``."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}")


@contextmanager
def _interruptible() -> Iterator[None]:
    """Within the block SIGINT and SIGTERM raise :class:`ConvertInterrupted` (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        raise ConvertInterrupted(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _run(work: Callable[[FrameJob], tuple[str, Any]], todo: list[FrameJob], jobs: int,
         stop: Callable[[], bool]) -> Iterator[tuple[FrameJob, str, Any]]:
    """``(job, *work(job))`` for the jobs of ``todo`` in order, in this process (``jobs`` 1) or in a pool of
    ``jobs`` workers with at most ``2 * jobs`` frames queued. Once ``stop()`` is true no new frame starts
    and the frames already started are still yielded. Closing the generator early (an exception in the
    caller, an interrupt) terminates the workers."""
    if jobs == 1 or len(todo) <= 1:
        for job in todo:
            if stop():
                return
            yield (job, *work(job))
        return
    ctx = _pool_context()
    alive_r, alive_w = ctx.Pipe(duplex=False)
    pool = ctx.Pool(min(jobs, len(todo)), initializer=_init_worker, initargs=(alive_r,))
    alive_r.close()
    try:
        queue: deque[tuple[FrameJob, Any]] = deque()
        pending = iter(todo)
        while True:
            while not stop() and len(queue) < 2 * jobs and (job := next(pending, None)) is not None:
                queue.append((job, pool.apply_async(work, (job,))))
            if not queue:
                break
            job, result = queue.popleft()
            yield (job, *result.get())
        pool.close()
        pool.join()
    finally:
        pool.terminate()
        alive_w.close()


@dataclass
class ConvertResult:
    """What a conversion did: frames written, up to date and skipped (with reasons), counts per split."""

    dataset: str
    out: Path
    written: int
    up_to_date: int
    skipped: list[dict[str, str]]
    counts: dict[str, int]

    def summary(self) -> str:
        """One line: written / up to date / skipped -> where (counts per split)."""
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        return (f"convert {self.dataset}: {self.written} frames written, {self.up_to_date} up to date, "
                f"{len(self.skipped)} skipped -> {self.out} ({counts or 'no frames'})")


def convert(dataset: str, root: str | Path, out: str | Path, config: Any = None, *,
            progress: bool = True, shard: tuple[int, int] | None = None, merge: bool = False,
            device: str | None = None) -> ConvertResult:
    """Convert the raw tree ``root`` of ``dataset`` into the prepared folder ``out``.

    Args:
        dataset: one of ``DATASETS``.
        root: raw tree (layout in the reader's docstring).
        out: prepared folder (created; layout in :mod:`psvdata.layout`).
        config: the dataset's ``*ConvertConfig`` (None: defaults).
        progress: show a tqdm bar.
        shard: ``(I, N)``: convert only shard I of N, into ``out/shards/IIII-of-NNNN`` (module docstring).
        merge: gather the N shards of ``out/shards`` into ``out`` (every frame must come from a shard).
        device: a torch device (``cuda``, ``cuda:1``, ``cpu``) for SNE, one frame at a time in this process
            (``jobs`` must be 1): the torch estimator of :func:`psvdata.geometry.sne_normals`, whose normals
            match the CPU kernel's to float32 rounding. None: SNE on the CPU in each worker.
    Returns:
        A :class:`ConvertResult`.
    Raises:
        DataError: bad raw input (``on_error="fail"``), a root in the wrong layout, or an output folder
            that cannot be written.
        ConvertInterrupted: SIGINT / SIGTERM (the finished frames are kept, see the module docstring).
    """
    if dataset not in CONFIGS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {list(DATASETS)}")
    config = make_config(dataset) if config is None else config
    if not isinstance(config, CONFIGS[dataset]):
        raise TypeError(f"config for {dataset} must be a {CONFIGS[dataset].__name__}, got {type(config).__name__}")
    if shard is not None and merge:
        raise ConfigError("convert: shard and merge exclude each other (run the shards, then merge)")
    if device is not None and config.jobs > 1:
        raise ConfigError(f"convert: device {device} runs SNE in this process, expected jobs 1, got {config.jobs}")
    root, out = Path(root).resolve(), Path(out).resolve()
    reader = make_reader(dataset, root, config)
    jobs = plan(dataset, reader, config)
    if not jobs:
        raise DataError(root, f"at least one {dataset} frame to convert", "no frames",
                        "check the layout and the category / city filters")
    run: dict[str, Any] = {}
    if shard is not None:
        out, run["shard"] = shard_folder(out, shard), list(check_shard(shard))
        jobs = jobs[run["shard"][0] - 1 :: run["shard"][1]]
    elif merge:
        run["merged_shards"] = link_shards(out)
    if device is not None:
        run["device"] = device
    ensure_dir(out)
    full = to_dict(config)
    params = {k: v for k, v in full.items() if k not in RUN_KEYS}
    fp = fingerprint(dataset, root, params)
    manifest: dict[str, Any] = {
        "dataset": dataset, "root": str(root), "psvdata_version": __version__, "parameters": params,
        "fingerprint": fp, "run": {k: full[k] for k in RUN_KEYS} | run,
    }
    write_json(out / MANIFEST_FILE, manifest | {"status": "running"})  # first: nothing reads the folder as complete
    (out / INDEX_FILE).unlink(missing_ok=True)

    rows: dict[tuple[str, str], dict[str, Any]] = {}
    hashes: dict[tuple[str, str], dict[str, str] | None] = {}  # raw contents as this run found them
    todo: list[FrameJob] = []
    skipped: list[dict[str, str]] = []
    failures: list[DataError] = []
    with _interruptible():
        try:
            for job in jobs:
                key = (job.split, job.frame.frame)
                try:
                    hashes[key] = source_hashes(job.frame, root)
                except DataError:
                    hashes[key] = None  # an unreadable source: the conversion reports it
                row = None if hashes[key] is None else _record_row(out, job, fp, hashes[key])
                if row is not None:
                    rows[key] = row
                else:
                    todo.append(job)
            up_to_date = len(rows)
            if merge and todo:
                failures.append(DataError(out, "an up-to-date frame from a shard for every planned frame",
                                          f"{len(todo)} of {len(jobs)} frames missing or converted with other "
                                          f"parameters or raw root (first: {todo[0].split}/{todo[0].frame.frame})",
                                          "run the shards with the same parameters and --root, then merge again"))
                todo = []
            with tqdm(total=len(jobs), initial=up_to_date, desc=f"convert {dataset}", unit="frame",
                      disable=not progress) as bar:
                work = partial(_process, dataset, config=config, root=root, out=out, fp=fp, device=device)
                with closing(_run(work, todo, config.jobs, stop=lambda: bool(failures))) as results:
                    for job, status, value in results:
                        if status == "ok":
                            rows[(job.split, job.frame.frame)] = value
                        elif config.on_error == "skip":
                            skipped.append({"frame": job.frame.frame, "split": job.split,
                                            "error": str(DataError(*value))})
                        else:
                            failures.append(DataError(*value))
                        bar.update(1)
        except ConvertInterrupted as exc:
            _finish(out, manifest | {"status": "interrupted", "error": str(exc)}, rows, skipped, todo, hashes)
            raise
    if failures:
        _finish(out, manifest | {"status": "failed", "error": str(failures[0])}, rows, skipped, todo, hashes)
        raise failures[0]
    counts = _finish(out, manifest | {"status": "complete"}, rows, skipped, todo, hashes)
    _remove_stale(out, rows)
    return ConvertResult(dataset, out, len(rows) - up_to_date, up_to_date, skipped, counts)


def _finish(out: Path, manifest: dict[str, Any], rows: dict[tuple[str, str], dict[str, Any]],
            skipped: list[dict[str, str]], todo: list[FrameJob],
            hashes: dict[tuple[str, str], dict[str, str] | None]) -> dict[str, int]:
    """Write the index (``index.csv`` when complete, else ``index.partial.csv``) from the frames of this
    run's parameters, then the manifest; returns the counts per split. A run that did not complete first
    adds the frames a worker finished (record written) whose result had not arrived, and removes the
    outputs of the frames it was to redo and did not finish (none is half-written or stale)."""
    complete = manifest["status"] == "complete"
    if not complete:
        for job in todo:
            key = (job.split, job.frame.frame)
            if key in rows:
                continue
            sources = hashes.get(key)
            row = None if sources is None else _record_row(out, job, manifest["fingerprint"], sources)
            if row is not None:
                rows[key] = row
                continue
            for rel in _output_paths(job).values():
                (out / rel).unlink(missing_ok=True)
            _record_path(out, job).unlink(missing_ok=True)
        for folder in _output_folders(out):  # temporary files of workers stopped mid-write
            for path in folder.glob(".*.tmp"):
                path.unlink(missing_ok=True)
    index = pd.DataFrame(sorted(rows.values(), key=lambda r: (r["split"], r["frame"])), columns=list(INDEX_COLUMNS))
    counts = {str(k): int(v) for k, v in index["split"].value_counts().sort_index().items()}
    labelled_splits = index.loc[index["has_label"].astype(bool), "split"]
    labelled = {str(k): int(v) for k, v in labelled_splits.value_counts().sort_index().items()}
    if manifest["dataset"] == "kitti":  # frames per depth source (depth_source auto mixes them)
        sources = [depth_source_of(src) for src in index["src_depth"]]
        manifest = manifest | {"depth_sources": {s: sources.count(s) for s in DEPTH_SOURCES}}
    write_text(out / (INDEX_FILE if complete else PARTIAL_INDEX_FILE), index.to_csv(index=False))
    write_json(out / MANIFEST_FILE, manifest | {"counts": counts, "labelled": labelled, "frames": len(index),
                                                "skipped": skipped})
    if complete:
        (out / PARTIAL_INDEX_FILE).unlink(missing_ok=True)
    return counts


def _remove_stale(out: Path, rows: dict[tuple[str, str], dict]) -> None:
    """Delete the files under ``<split>/<modality>/`` and ``records/<split>/`` that no row of the new index lists."""
    keep = {row[m] for row in rows.values() for m in MODALITIES if row[m]}
    keep |= {f"{RECORDS_DIR}/{split}/{frame}.json" for split, frame in rows}
    for folder in _output_folders(out):
        for path in folder.iterdir():
            if path.is_file() and path.relative_to(out).as_posix() not in keep:
                os.remove(path)


def _output_folders(out: Path) -> list[Path]:
    """The existing folders this converter writes frames and records into."""
    folders = [out / split / m for split in PREPARED_SPLITS for m in MODALITIES]
    return [f for f in folders + [out / RECORDS_DIR / split for split in PREPARED_SPLITS] if f.is_dir()]
