"""The one table of the datasets ``psvdata convert`` and ``psvdata check`` know, and the functions that
dispatch through it.

Each entry names the module that defines the dataset's ``CONVERTER`` (a
:class:`~psvdata.convert.frame.DatasetConverter`: config, reader options, frame planning, compute, required
raw files). Adding a dataset is one module beside this one plus one line in ``CONVERTERS`` (and its reader
in :mod:`psvdata.readers`). Modules are imported on first use, so the CLI can list the names cheaply.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from psvdata.convert.frame import DatasetConverter, FrameJob, PreparedArrays

CONVERTERS = {
    "kitti": "psvdata.convert.kitti",
    "cityscapes": "psvdata.convert.cityscapes",
    "orfd": "psvdata.convert.orfd",
    "indoor": "psvdata.convert.indoor",
}
DATASETS = tuple(CONVERTERS)


def converter(dataset: str) -> DatasetConverter:
    """The :class:`DatasetConverter` of ``dataset``; ValueError naming the choices."""
    if dataset not in CONVERTERS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {list(DATASETS)}")
    return importlib.import_module(CONVERTERS[dataset]).CONVERTER


def config_class(dataset: str) -> type:
    """The convert config dataclass of ``dataset``."""
    return converter(dataset).config


def make_config(dataset: str, values: dict[str, Any] | None = None) -> Any:
    """The frozen convert config of ``dataset`` from a ``convert.<dataset>`` mapping (unknown keys rejected)."""
    from psvdata.config import build_config

    return build_config(config_class(dataset), dict(values or {}), where=f"convert.{dataset}")


def make_reader(dataset: str, root: str | Path, config: Any) -> Any:
    """The reader of ``dataset`` opened with the reader options of ``config``."""
    return converter(dataset).open_reader(root, config)


def plan(dataset: str, reader: Any, config: Any) -> list[FrameJob]:
    """Every frame to convert with its prepared split, sorted by split then frame (splits: the dataset
    module's docstring)."""
    return sorted(converter(dataset).plan(reader, config), key=lambda j: (j.split, j.frame.frame))


def compute_frame(dataset: str, job: FrameJob, config: Any, *, with_normals: bool = True) -> PreparedArrays:
    """Read and compute one frame in memory (no file written); DataError on bad input.

    Args:
        with_normals: False skips the SNE normals (``normals`` is None): what ``psvdata check`` validates.
    """
    return converter(dataset).compute(job, config, with_normals)


def required_files(dataset: str, job: FrameJob, config: Any) -> dict[str, Path]:
    """The raw partner files conversion needs for ``job``, by role."""
    return converter(dataset).required(job, config)
