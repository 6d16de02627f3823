"""Pure geometry functions (no I/O, no config): projection, densification, normals, disparity, BEV.

Shapes are in each docstring and checked at entry; a wrong shape raises a ValueError naming the
expected and actual shapes.

The names below are imported from their modules on first use (PEP 562): a command that needs only the
BEV grid or the normals does not pay for scipy's triangulation or every numba kernel (about 1.4 s of
the start of each ``psvnet evaluate`` before).
"""

from __future__ import annotations

import importlib
from typing import Any

_MODULE_OF = {
    "BevPixelMap": "bev",
    "backproject": "normals",
    "bev_pixel_map": "bev",
    "densify_depth": "densify",
    "disparity_to_depth": "disparity",
    "lidar_to_depth": "projection",
    "pca_normals": "normals",
    "project_points": "projection",
    "resize_disparity": "disparity",
    "road_homography": "bev",
    "sne_normals": "normals",
    "to_bev": "bev",
    "velo_to_image_matrix": "projection",
}

__all__ = sorted(_MODULE_OF)


def __getattr__(name: str) -> Any:
    if name not in _MODULE_OF:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_MODULE_OF[name]}"), name)


def __dir__() -> list[str]:
    return __all__
