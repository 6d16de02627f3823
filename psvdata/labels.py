"""Label tables, defined once: conversion, evaluation and figures all import these.

Prepared labels everywhere are uint8 maps: ``NAVIGABLE`` (1), ``NON_NAVIGABLE`` (0), ``IGNORE`` (255).

GT decoders accept only the values of their dataset's table: a colour or id outside it (a repainted or
foreign GT file) raises :class:`UnknownLabelError` with the values and pixel counts found, unless
``unknown="ignore"`` (convert option ``unknown_labels: ignore``) maps those pixels to ``IGNORE``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

UnknownLabels = Literal["error", "ignore"]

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


KITTI_GT_RGB = (KITTI_ROAD_RGB, KITTI_VALID_RGB, KITTI_EXCLUDED_RGB)


class UnknownLabelError(ValueError):
    """GT values outside the dataset's table: ``values`` (as printed) and their pixel ``counts``."""

    def __init__(self, table: str, values: list[str], counts: list[int], total: int) -> None:
        self.table, self.values, self.counts, self.total = table, values, counts, total
        shown = ", ".join(f"{v} x {n}" for v, n in zip(values[:5], counts[:5], strict=True))
        more = f" and {len(values) - 5} more values" if len(values) > 5 else ""
        super().__init__(f"{sum(counts)} of {total} pixels outside {table}: {shown}{more}")


def _unknown(table: str, found: np.ndarray, bad: np.ndarray, unknown: UnknownLabels, label: np.ndarray) -> None:
    """Raise for the pixels ``bad`` (error) or set them to IGNORE in ``label`` (ignore)."""
    if not bad.any():
        return
    if unknown == "ignore":
        label[bad] = IGNORE
        return
    values, counts = np.unique(found[bad].reshape(-1, found.shape[-1]) if found.ndim == 3 else found[bad],
                               axis=0, return_counts=True)
    order = np.argsort(-counts, kind="stable")
    names = [str(tuple(int(x) for x in np.atleast_1d(values[i]))) if found.ndim == 3 else str(int(values[i]))
             for i in order]
    raise UnknownLabelError(table, names, [int(counts[i]) for i in order], int(bad.size))


def decode_kitti_road_gt(gt_rgb: np.ndarray, *, unknown: UnknownLabels = "error") -> np.ndarray:
    """KITTI road GT (H, W, 3) uint8 RGB -> (H, W) uint8 label: magenta road 1, red 0, black 255.

    Raises:
        UnknownLabelError: a colour other than ``KITTI_GT_RGB`` (``unknown="ignore"``: such pixels -> 255).
    """
    label = np.full(gt_rgb.shape[:2], IGNORE, np.uint8)
    road = np.all(gt_rgb == KITTI_ROAD_RGB, axis=-1)
    valid = np.all(gt_rgb == KITTI_VALID_RGB, axis=-1)
    label[valid] = NON_NAVIGABLE
    label[road] = NAVIGABLE
    bad = ~(road | valid | np.all(gt_rgb == KITTI_EXCLUDED_RGB, axis=-1))
    _unknown("the KITTI road GT colours (255,0,255) road, (255,0,0) non-road, (0,0,0) not evaluated",
             gt_rgb, bad, unknown, label)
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


def decode_cityscapes_label_ids(label_ids: np.ndarray, *, ignore_void: bool = False,
                                unknown: UnknownLabels = "error") -> np.ndarray:
    """``gtFine_labelIds`` (H, W) uint8 -> (H, W) uint8 label: road (id 7) navigable, rest not.

    Raises:
        UnknownLabelError: an id not in ``CITYSCAPES_LABELS`` (``unknown="ignore"``: such pixels -> 255).
    """
    label = np.where(label_ids == CITYSCAPES_ROAD_ID, NAVIGABLE, NON_NAVIGABLE).astype(np.uint8)
    if ignore_void:
        label[np.isin(label_ids, CITYSCAPES_VOID_IDS)] = IGNORE
    bad = ~np.isin(label_ids, [lab.id for lab in CITYSCAPES_LABELS])
    _unknown(f"the Cityscapes label ids 0-{max(lab.id for lab in CITYSCAPES_LABELS)}", label_ids, bad, unknown, label)
    return label


# --- ORFD ----------------------------------------------------------------------------------------
ORFD_TRAVERSABLE = 255
ORFD_NON_TRAVERSABLE = 0
ORFD_SKY = 128  # "unreachable"
ORFD_FREESPACE_THRESHOLD = 200  # the reference code counts value > 200 as freespace


ORFD_GT_VALUES = (ORFD_TRAVERSABLE, ORFD_NON_TRAVERSABLE, ORFD_SKY)


def decode_orfd_gt(gt: np.ndarray, *, ignore_sky: bool = False, unknown: UnknownLabels = "error") -> np.ndarray:
    """ORFD ``_fillcolor.png`` (H, W) uint8 -> (H, W) uint8 label (value > 200 is freespace).

    Raises:
        UnknownLabelError: a value other than 255 / 0 / 128 (``unknown="ignore"``: such pixels -> 255).
    """
    label = np.where(gt > ORFD_FREESPACE_THRESHOLD, NAVIGABLE, NON_NAVIGABLE).astype(np.uint8)
    if ignore_sky:
        label[gt == ORFD_SKY] = IGNORE
    _unknown("the ORFD GT values 255 traversable, 0 non-traversable, 128 sky", gt, ~np.isin(gt, ORFD_GT_VALUES),
             unknown, label)
    return label
