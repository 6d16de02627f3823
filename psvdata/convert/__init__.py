"""``psvdata convert``: a raw dataset -> the one prepared layout of :mod:`psvdata.layout`.

Per frame: read the raw files (:mod:`psvdata.readers`), compute the depth used (KITTI: the velodyne
scan projected with ``lidar_to_depth`` then densified, or SNE-RoadSeg's ``depth_u16``; Cityscapes:
disparity -> depth; ORFD: ``dense_depth``; INDOOR: depth / ``depth_scale``), SNE normals from that
depth (``horizon_mask`` on for KITTI only), the label (1 / 0 / 255), and write them atomically.

Modules:
    ``registry``: the one table of datasets (name -> module) and the dispatch through it
    (``make_config``, ``make_reader``, ``plan``, ``compute_frame``, ``required_files``).
    ``kitti``, ``cityscapes``, ``orfd``, ``indoor``: one per dataset: its config, frame planning and
    splits (in each docstring), compute, required raw files.
    ``frame``: what they share (``FrameJob``, ``PreparedArrays``, ``write_frame``).
    ``runner``: the incremental, atomic run and its manifest (:func:`convert`; re-runs, failures).
    ``workers``: the worker pool and interrupts. ``shards``: ``--shard I/N`` and ``--merge``.

The names below are re-exported here and imported on first use (``from psvdata.convert import convert``),
so that importing the package, e.g. for the dataset names of the CLI, stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "psvdata.convert.registry": ("DATASETS", "CONVERTERS", "converter", "config_class", "make_config",
                                 "make_reader", "plan", "compute_frame", "required_files"),
    "psvdata.convert.frame": ("OnError", "FrameJob", "PreparedArrays", "DatasetConverter", "check_depth",
                              "depth_to_png", "write_frame"),
    "psvdata.convert.runner": ("RUN_KEYS", "PREPARED_SPLITS", "RECORDS_DIR", "ConvertResult", "convert",
                               "fingerprint", "source_hashes"),
    "psvdata.convert.workers": ("ConvertInterrupted",),
    "psvdata.convert.shards": ("SHARDS_DIR", "check_shard", "shard_folder", "link_shards"),
    "psvdata.convert.kitti": ("KittiConvertConfig",),
    "psvdata.convert.cityscapes": ("CityscapesConvertConfig",),
    "psvdata.convert.orfd": ("OrfdConvertConfig",),
    "psvdata.convert.indoor": ("IndoorConvertConfig",),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = [*_WHERE, "CONFIGS"]


def __getattr__(name: str) -> Any:
    if name == "CONFIGS":  # dataset -> convert config class
        from psvdata.convert.registry import DATASETS, config_class

        return {d: config_class(d) for d in DATASETS}
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name]), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
