"""Raw-dataset readers, one per dataset, each with the same small interface.

``reader = get_reader("kitti")(root, ...)``; ``reader.splits``; ``reader.frames(split)`` -> sorted
frame records whose methods load the files lazily; ``reader.orphans(split)`` -> partner files without
an image. Each module's docstring documents the on-disk tree it expects.
"""

from __future__ import annotations

import importlib
from typing import Any

DATASETS = ("kitti", "cityscapes", "orfd", "indoor")
_READERS = {
    "kitti": "psvdata.readers.kitti:KittiRoad",
    "cityscapes": "psvdata.readers.cityscapes:Cityscapes",
    "orfd": "psvdata.readers.orfd:Orfd",
    "indoor": "psvdata.readers.indoor:Indoor",
}


def get_reader(name: str) -> Any:
    """The reader class of dataset ``name`` (one of ``DATASETS``); ValueError naming the choices."""
    if name not in _READERS:
        raise ValueError(f"unknown dataset {name!r}; expected one of {list(DATASETS)}")
    module, attribute = _READERS[name].split(":")
    return getattr(importlib.import_module(module), attribute)
