"""Label tables, defined once: conversion, evaluation and figures all import these.

Prepared labels everywhere are uint8 maps: ``NAVIGABLE`` (1), ``NON_NAVIGABLE`` (0), ``IGNORE`` (255).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

IGNORE = 255
NAVIGABLE = 1
NON_NAVIGABLE = 0

# Colours used in figures (RGB).
NAVIGABLE_COLOUR = (255, 0, 255)
NON_NAVIGABLE_COLOUR = (255, 0, 0)
IGNORE_COLOUR = (0, 0, 0)


# --- KITTI road ----------------------------------------------------------------------------------
KITTI_CATEGORIES = ("um", "umm", "uu")
KITTI_ROAD_RGB = (255, 0, 255)  # magenta: road
KITTI_VALID_RGB = (255, 0, 0)  # red: evaluated non-road
KITTI_EXCLUDED_RGB = (0, 0, 0)  # black: not evaluated


def decode_kitti_road_gt(gt_rgb: np.ndarray) -> np.ndarray:
    """KITTI road GT (H, W, 3) uint8 RGB -> (H, W) uint8 label: road = blue > 0, valid = red > 0."""
    label = np.full(gt_rgb.shape[:2], IGNORE, np.uint8)
    valid = gt_rgb[..., 0] > 0
    label[valid] = NON_NAVIGABLE
    label[valid & (gt_rgb[..., 2] > 0)] = NAVIGABLE
    return label


# --- Cityscapes ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class CityscapesLabel:
    """One Cityscapes class: name, label id (as in ``gtFine_labelIds``) and RGB colour."""

    name: str
    id: int
    colour: tuple[int, int, int]


CITYSCAPES_LABELS = (
    CityscapesLabel("unlabeled", 0, (0, 0, 0)),
    CityscapesLabel("ego vehicle", 1, (0, 0, 0)),
    CityscapesLabel("rectification border", 2, (0, 0, 0)),
    CityscapesLabel("out of roi", 3, (0, 0, 0)),
    CityscapesLabel("static", 4, (0, 0, 0)),
    CityscapesLabel("dynamic", 5, (111, 74, 0)),
    CityscapesLabel("ground", 6, (81, 0, 81)),
    CityscapesLabel("road", 7, (128, 64, 128)),
    CityscapesLabel("sidewalk", 8, (244, 35, 232)),
    CityscapesLabel("parking", 9, (250, 170, 160)),
    CityscapesLabel("rail track", 10, (230, 150, 140)),
    CityscapesLabel("building", 11, (70, 70, 70)),
    CityscapesLabel("wall", 12, (102, 102, 156)),
    CityscapesLabel("fence", 13, (190, 153, 153)),
    CityscapesLabel("guard rail", 14, (180, 165, 180)),
    CityscapesLabel("bridge", 15, (150, 100, 100)),
    CityscapesLabel("tunnel", 16, (150, 120, 90)),
    CityscapesLabel("pole", 17, (153, 153, 153)),
    CityscapesLabel("polegroup", 18, (153, 153, 153)),
    CityscapesLabel("traffic light", 19, (250, 170, 30)),
    CityscapesLabel("traffic sign", 20, (220, 220, 0)),
    CityscapesLabel("vegetation", 21, (107, 142, 35)),
    CityscapesLabel("terrain", 22, (152, 251, 152)),
    CityscapesLabel("sky", 23, (70, 130, 180)),
    CityscapesLabel("person", 24, (220, 20, 60)),
    CityscapesLabel("rider", 25, (255, 0, 0)),
    CityscapesLabel("car", 26, (0, 0, 142)),
    CityscapesLabel("truck", 27, (0, 0, 70)),
    CityscapesLabel("bus", 28, (0, 60, 100)),
    CityscapesLabel("caravan", 29, (0, 0, 90)),
    CityscapesLabel("trailer", 30, (0, 0, 110)),
    CityscapesLabel("train", 31, (0, 80, 100)),
    CityscapesLabel("motorcycle", 32, (0, 0, 230)),
    CityscapesLabel("bicycle", 33, (119, 11, 32)),
)
CITYSCAPES_ID = {label.name: label.id for label in CITYSCAPES_LABELS}
CITYSCAPES_ROAD_ID = CITYSCAPES_ID["road"]
CITYSCAPES_VOID_IDS = (0, 1, 2, 3)  # may be mapped to IGNORE (option ``ignore_void``)


def decode_cityscapes_label_ids(label_ids: np.ndarray, *, ignore_void: bool = False) -> np.ndarray:
    """``gtFine_labelIds`` (H, W) uint8 -> (H, W) uint8 label: road (id 7) navigable, rest not."""
    label = np.where(label_ids == CITYSCAPES_ROAD_ID, NAVIGABLE, NON_NAVIGABLE).astype(np.uint8)
    if ignore_void:
        label[np.isin(label_ids, CITYSCAPES_VOID_IDS)] = IGNORE
    return label


# --- ORFD ----------------------------------------------------------------------------------------
ORFD_TRAVERSABLE = 255
ORFD_NON_TRAVERSABLE = 0
ORFD_SKY = 128  # "unreachable"
ORFD_FREESPACE_THRESHOLD = 200  # the reference code counts value > 200 as freespace


def decode_orfd_gt(gt: np.ndarray, *, ignore_sky: bool = False) -> np.ndarray:
    """ORFD ``_fillcolor.png`` (H, W) uint8 -> (H, W) uint8 label (value > 200 is freespace)."""
    label = np.where(gt > ORFD_FREESPACE_THRESHOLD, NAVIGABLE, NON_NAVIGABLE).astype(np.uint8)
    if ignore_sky:
        label[gt == ORFD_SKY] = IGNORE
    return label
