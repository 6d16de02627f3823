"""Pure geometry functions (no I/O, no config): projection, densification, normals, disparity, BEV.

Shapes are in each docstring and checked at entry; a wrong shape raises a ValueError naming the
expected and actual shapes.
"""

from __future__ import annotations

from psvdata.geometry.bev import BevPixelMap, bev_pixel_map, road_homography, to_bev
from psvdata.geometry.densify import densify_depth
from psvdata.geometry.disparity import disparity_to_depth, resize_disparity
from psvdata.geometry.normals import backproject, pca_normals, sne_normals
from psvdata.geometry.projection import lidar_to_depth, project_points, velo_to_image_matrix

__all__ = [
    "BevPixelMap",
    "backproject",
    "bev_pixel_map",
    "densify_depth",
    "disparity_to_depth",
    "lidar_to_depth",
    "pca_normals",
    "project_points",
    "resize_disparity",
    "road_homography",
    "sne_normals",
    "to_bev",
    "velo_to_image_matrix",
]
