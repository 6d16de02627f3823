"""Synthetic datasets in the four real raw formats (KITTI road, Cityscapes, ORFD, INDOOR).

Procedural 3-D scenes (``urban``, ``orfd``, ``indoor``) are ray cast (``raycast``) by pinhole cameras
and a spinning LiDAR (``camera``) and shaded (``shading``); each dataset module writes its exact raw
layout plus a separate truth folder (exact depth, normals, label; layout in ``render``). Entry points:
``generator(name)`` -> (config class, ``synth_<name>(cfg, out, truth)``), ``psvdata synth``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

DATASETS = {
    "kitti": ("psvdata.synth.kitti", "KittiSynthConfig", "synth_kitti"),
    "cityscapes": ("psvdata.synth.cityscapes", "CityscapesSynthConfig", "synth_cityscapes"),
    "orfd": ("psvdata.synth.orfd", "OrfdSynthConfig", "synth_orfd"),
    "indoor": ("psvdata.synth.indoor", "IndoorSynthConfig", "synth_indoor"),
}


def generator(name: str) -> tuple[type, Callable[..., Any]]:
    """(config dataclass, generator function) of dataset ``name`` (one of ``DATASETS``)."""
    if name not in DATASETS:
        raise KeyError(f"unknown synthetic dataset {name!r}; expected one of {sorted(DATASETS)}")
    module, cfg, fn = DATASETS[name]
    mod = importlib.import_module(module)
    return getattr(mod, cfg), getattr(mod, fn)
