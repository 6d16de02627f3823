"""ORFD conversion: depth from ``dense_depth``, SNE normals, the traversable GT as label.

Splits (prepared <- raw): ``train`` <- training, ``val`` <- validation, ``test`` <- testing (a flat folder
-> ``test``).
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
from psvdata.errors import DataError
from psvdata.io import missing_reason
from psvdata.labels import UnknownLabels
from psvdata.readers.base import check_same_size
from psvdata.readers.orfd import FLAT_SPLIT, Orfd

PREPARED_SPLIT = {"training": "train", "validation": "val", "testing": "test", FLAT_SPLIT: "test"}  # raw -> prepared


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
        check_run(self)


def open_reader(root: Path, config: OrfdConvertConfig) -> Orfd:
    """The ORFD reader of ``root`` (split folders or one flat folder)."""
    return Orfd(root)


def plan(reader: Orfd, config: OrfdConvertConfig) -> list[FrameJob]:
    """Each raw split to its prepared split (``PREPARED_SPLIT``); unlabelled where GT is missing and allowed."""
    jobs = []
    for raw in reader.splits:
        for f in reader.frames(raw):
            labelled = config.require_gt or f.gt_path.is_file()
            jobs.append(FrameJob(f, PREPARED_SPLIT[raw], labelled))
    return jobs


def compute(job: FrameJob, cfg: OrfdConvertConfig, with_normals: bool) -> PreparedArrays:
    """One ORFD frame in memory: dense depth, normals, traversable label, K."""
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
    normals = normals_if(depth, calib.K, cfg.horizon_mask, with_normals)
    return PreparedArrays(rgb, depth, normals, label, {"K": as_matrix(calib.K)},
                          {"depth": f.dense_depth_path, "label": f.gt_path if has_gt else None, "calib": f.calib_path})


def required(job: FrameJob, config: OrfdConvertConfig) -> dict[str, Path]:
    """Dense depth, calib and, with ``require_gt``, the GT image."""
    f = job.frame
    return {"dense depth": f.dense_depth_path, "calib": f.calib_path} | (
        {"GT": f.gt_path} if config.require_gt else {})


CONVERTER = DatasetConverter("orfd", OrfdConvertConfig, open_reader, plan, compute, required)
