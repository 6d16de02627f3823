"""How much a prepared folder's normals and labels look like real data: statistics to compare a synthetic
folder with a real one (``psvdata fidelity``).

Every statistic is computed per frame and summarised over the frames as mean, min and max. Shares are
fractions in [0, 1], angles in degrees, distances in pixels of the resolution they are computed at.

- measured: a normal is measured when it is not the no-depth sentinel (0, 0, -1).
- non-flat: a measured normal more than ``FLAT_DEG`` from the frame's road-plane normal, the normalised
  median of the measured normals of its GT-navigable pixels ((0, -1, 0) when there are none).
- bands: pixels at a distance ``lo..hi`` px outside the GT-navigable region (Euclidean distance transform).
- kerb visibility: left- and rightmost navigable pixels of the lower 60 % of the navigable rows, looking
  outward along the row for a non-flat pixel; "chance" runs the same test inside the region.
- bottom half: a label-free ground normal, the median of the measured normals of the lower half rows.
- region shape: share, top row, centroid of the GT-navigable region; mean pairwise IoU across frames.
- colour edges (frames with RGB): a pixel is off-colour when its chromaticity (R, G) / (R + G + B) lies more
  than ``COLOUR_CHROMA`` (the threshold of "PSV-Net, ours"' colour barrier) from the median chromaticity of the
  GT-navigable pixels; ``colour_edge_within_5``: boundary points with an off-colour pixel within 5 px outward
  (the kerb test on colour), its chance level from ``CHANCE_INSET`` px inside, and the off-colour share of the
  road interior (false edges). RGB + GT pairs without depth (e.g. the ORFD GT samples) give these and the
  region shape only (:func:`pairs_stats`).

Decision: the pixel distances are the same at the network input size as at full resolution (they are what
the network sees at that size), so band statistics at a small size span a larger part of the scene.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt

from psvdata.errors import DataError
from psvdata.labels import NAVIGABLE
from psvdata.layout import INDEX_FILE, prepared_frames

SENTINEL = np.array([0.0, 0.0, -1.0], np.float32)  # the prepared normal where there is no depth
DEFAULT_UP = np.array([0.0, -1.0, 0.0])  # road-plane normal without navigable measured pixels (y down)
FLAT_DEG = 20.0
INTERIOR_PX = 11
BANDS = ((1, 1), (1, 3), (4, 8), (9, 20), (21, 40))
KERB_PX = (5, 10, 20)
LOWER_ROWS = 0.6  # share of the navigable rows, from the bottom, that the kerb test uses
CHANCE_INSET, CHANCE_PX = 13, 5
COLOUR_CHROMA, COLOUR_PX = 0.03, 5
COLOUR_KEYS = ("colour_edge_within_5", "colour_edge_chance", "colour_interior_off")
LABELLED_KEYS = ("road_interior_nonflat", *(f"{kind}_out_{lo}_{hi}" for lo, hi in BANDS
                                            for kind in ("nonflat", "measured")),
                 *(f"kerb_within_{k}" for k in KERB_PX), "kerb_chance",
                 "nav_share", "nav_top_row", "nav_centroid_x", "nav_centroid_y", "nav_mean_iou")
LABEL_FREE_KEYS = ("measured", "bottom_nonflat", "bottom_angle_p50_deg", "bottom_angle_p90_deg")
STAT_KEYS = (*LABEL_FREE_KEYS, *LABELLED_KEYS, *COLOUR_KEYS)


def measured_mask(normals: np.ndarray) -> np.ndarray:
    """(H, W) bool: ``normals`` (3, H, W) differ from the sentinel (0, 0, -1)."""
    return ~np.all(normals == SENTINEL[:, None, None], axis=0)


def median_normal(normals: np.ndarray, mask: np.ndarray, default: np.ndarray = DEFAULT_UP) -> np.ndarray:
    """(3,) unit vector: the normalised component-wise median of ``normals`` (3, H, W) over ``mask``."""
    if not mask.any():
        return default
    median = np.median(normals[:, mask].astype(np.float64), axis=1)
    norm = np.linalg.norm(median)
    return median / norm if norm > 0 else default


def angles_deg(normals: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(H, W) angle in degrees between each normal of ``normals`` (3, H, W) and ``reference`` (3,)."""
    cos = np.tensordot(reference.astype(np.float32), normals, axes=1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def share(values: np.ndarray, mask: np.ndarray) -> float:
    """Mean of the bool ``values`` over ``mask``; NaN for an empty mask."""
    return float(values[mask].mean()) if mask.any() else float("nan")


def label_free_stats(normals: np.ndarray) -> dict[str, float]:
    """Statistics of one frame's normals (3, H, W) that need no label (keys ``LABEL_FREE_KEYS``)."""
    measured = measured_mask(normals)
    bottom = np.zeros_like(measured)
    bottom[measured.shape[0] // 2:] = True
    bottom &= measured
    angles = angles_deg(normals, median_normal(normals, bottom))[bottom]
    p50, p90 = np.percentile(angles, (50, 90)) if angles.size else (float("nan"),) * 2
    nonflat = float((angles > FLAT_DEG).mean()) if angles.size else float("nan")
    return {"measured": float(measured.mean()), "bottom_nonflat": nonflat,
            "bottom_angle_p50_deg": float(p50), "bottom_angle_p90_deg": float(p90)}


def nonflat_mask(normals: np.ndarray, nav: np.ndarray) -> np.ndarray:
    """(H, W) bool: measured normals more than ``FLAT_DEG`` from the road-plane normal of ``nav`` (H, W) bool."""
    measured = measured_mask(normals)
    return measured & (angles_deg(normals, median_normal(normals, nav & measured)) > FLAT_DEG)


def band_stats(nonflat: np.ndarray, measured: np.ndarray, nav: np.ndarray) -> dict[str, float]:
    """Interior and outside-band shares of one frame; all arguments (H, W) bool."""
    inside = distance_transform_edt(nav)  # distance of a navigable pixel to the nearest other pixel
    outside = distance_transform_edt(~nav)  # distance of a non-navigable pixel to the region
    stats = {"road_interior_nonflat": share(nonflat, nav & (inside >= INTERIOR_PX) & measured)}
    for lo, hi in BANDS:
        band = ~nav & (outside >= lo) & (outside <= hi)
        stats[f"nonflat_out_{lo}_{hi}"] = share(nonflat, band & measured)
        stats[f"measured_out_{lo}_{hi}"] = share(measured, band)
    return stats


@dataclass(frozen=True)
class Boundary:
    """A boundary point: row, column and outward step (-1 left, +1 right) along the row."""

    row: int
    col: int
    step: int


def boundary_points(nav: np.ndarray) -> list[Boundary]:
    """Left- and rightmost navigable pixels of the lower ``LOWER_ROWS`` of the rows of ``nav`` (H, W) bool
    that have any, without those on the image border."""
    rows = np.flatnonzero(nav.any(axis=1))
    rows = rows[int(round(len(rows) * (1 - LOWER_ROWS))):]
    width = nav.shape[1]
    points = []
    for row in rows:
        cols = np.flatnonzero(nav[row])
        if cols[0] > 0:
            points.append(Boundary(int(row), int(cols[0]), -1))
        if cols[-1] < width - 1:
            points.append(Boundary(int(row), int(cols[-1]), 1))
    return points


def _window(point: Boundary, start: int, length: int, width: int) -> np.ndarray:
    """Columns ``start .. start + length - 1`` steps outward of ``point`` that lie in the image."""
    cols = point.col + point.step * np.arange(start, start + length)
    return cols[(cols >= 0) & (cols < width)]


def kerb_stats(nonflat: np.ndarray, nav: np.ndarray) -> dict[str, float]:
    """Share of boundary points with a non-flat pixel within k px outward (``kerb_within_<k>``), and the chance
    level ``kerb_chance``: from ``CHANCE_INSET`` px inside, within ``CHANCE_PX`` px outward, inside the region."""
    points = boundary_points(nav)
    width = nav.shape[1]
    stats = {f"kerb_within_{k}": float(np.mean([nonflat[p.row, _window(p, 1, k, width)].any() for p in points]))
             if points else float("nan") for k in KERB_PX}
    chance = []
    for p in points:
        cols = _window(p, -CHANCE_INSET, CHANCE_PX + 1, width)  # the inset point, then its window outward
        if len(cols) == CHANCE_PX + 1 and nav[p.row, cols].all():
            chance.append(nonflat[p.row, cols[1:]].any())
    stats["kerb_chance"] = float(np.mean(chance)) if chance else float("nan")
    return stats


def off_colour(rgb: np.ndarray, nav: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of ``rgb`` (H, W, 3) uint8 whose chromaticity lies more than ``COLOUR_CHROMA`` from
    the median chromaticity of the ``nav`` pixels."""
    x = rgb.astype(np.float64)
    chroma = x[..., :2] / (x.sum(axis=-1, keepdims=True) + 1e-3 * 255)
    reference = np.median(chroma[nav], axis=0)
    return np.linalg.norm(chroma - reference, axis=-1) > COLOUR_CHROMA


def colour_stats(rgb: np.ndarray, nav: np.ndarray) -> dict[str, float]:
    """``COLOUR_KEYS`` of ``rgb`` (H, W, 3) uint8 and the GT region ``nav`` (H, W) bool (module docstring)."""
    if not nav.any():
        return {key: float("nan") for key in COLOUR_KEYS}
    off = off_colour(rgb, nav)
    edges = kerb_stats(off, nav)
    interior = distance_transform_edt(nav) >= INTERIOR_PX
    return {"colour_edge_within_5": edges[f"kerb_within_{COLOUR_PX}"], "colour_edge_chance": edges["kerb_chance"],
            "colour_interior_off": share(off, interior)}


def shape_stats(nav: np.ndarray) -> dict[str, float]:
    """Share of the image, top row (fraction of H) and centroid (x / W, y / H) of ``nav`` (H, W) bool."""
    h, w = nav.shape
    if not nav.any():
        return {"nav_share": 0.0, "nav_top_row": float("nan"), "nav_centroid_x": float("nan"),
                "nav_centroid_y": float("nan")}
    rows, cols = np.nonzero(nav)
    return {"nav_share": float(nav.mean()), "nav_top_row": float(rows.min() / h),
            "nav_centroid_x": float(cols.mean() / w), "nav_centroid_y": float(rows.mean() / h)}


def frame_stats(normals: np.ndarray, label: np.ndarray | None, rgb: np.ndarray | None = None) -> dict[str, float]:
    """All per-frame statistics of ``normals`` (3, H, W) float32 and ``label`` (H, W) uint8 (None: the
    label-free ones only); with ``rgb`` (H, W, 3) uint8 the colour edges too."""
    stats = label_free_stats(normals)
    if label is None:
        return stats
    nav = label == NAVIGABLE
    nonflat = nonflat_mask(normals, nav)
    colour = {} if rgb is None else colour_stats(rgb, nav)
    return {**stats, **band_stats(nonflat, measured_mask(normals), nav), **kerb_stats(nonflat, nav),
            **shape_stats(nav), **colour}


def pairwise_ious(masks: list[np.ndarray]) -> np.ndarray:
    """IoU of every pair of the (H, W) bool ``masks`` (resized nearest to the first one's size), a 1-D array."""
    h, w = masks[0].shape
    flat = np.stack([cv2.resize(m.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).ravel()
                     for m in masks]).astype(np.float32)
    inter = flat @ flat.T
    area = flat.sum(axis=1)
    union = area[:, None] + area[None, :] - inter
    pairs = np.triu_indices(len(masks), k=1)
    return np.where(union[pairs] > 0, inter[pairs] / np.maximum(union[pairs], 1.0), 1.0)


def resample(normals: np.ndarray, label: np.ndarray | None, size: tuple[int, int]
             ) -> tuple[np.ndarray, np.ndarray | None]:
    """``normals`` (3, H, W) and ``label`` (H, W) at ``size`` (h, w): normals area-averaged over measured pixels
    (a cell is measured when at least half its source is; its mean is renormalised; else the sentinel),
    label nearest."""
    h, w = size
    measured = measured_mask(normals).astype(np.float32)
    weighted = np.moveaxis(normals * measured, 0, -1)  # (H, W, 3) for cv2
    total = cv2.resize(weighted, (w, h), interpolation=cv2.INTER_AREA)
    cover = cv2.resize(measured, (w, h), interpolation=cv2.INTER_AREA)
    norm = np.linalg.norm(total, axis=-1)
    keep = (cover >= 0.5) & (norm > 0)
    out = np.broadcast_to(SENTINEL, (h, w, 3)).copy()
    out[keep] = total[keep] / norm[keep, None]
    small = None if label is None else cv2.resize(label, (w, h), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(np.moveaxis(out, -1, 0)).astype(np.float32), small


def summarise(values: Iterable[float]) -> dict[str, float | int | None]:
    """``{"mean", "min", "max", "frames"}`` of the finite ``values`` (None where there are none)."""
    finite = np.array([v for v in values if np.isfinite(v)], np.float64)
    if not finite.size:
        return {"mean": None, "min": None, "max": None, "frames": 0}
    return {"mean": float(finite.mean()), "min": float(finite.min()), "max": float(finite.max()),
            "frames": int(finite.size)}


def summarise_frames(per_frame: list[dict[str, float]], masks: list[np.ndarray]) -> dict[str, dict]:
    """Statistics of ``STAT_KEYS`` over frames (labelled keys only when ``masks``, the GT regions, exist)."""
    keys = STAT_KEYS if masks else LABEL_FREE_KEYS
    out = {key: summarise(f[key] for f in per_frame if key in f) for key in keys if key != "nav_mean_iou"}
    if masks:
        ious = pairwise_ious(masks) if len(masks) > 1 else np.array([])
        out["nav_mean_iou"] = summarise(ious) | {"frames": len(masks)}
    return out


def folder_stats(root: str | Path, split: str | None = None,
                 input_size: tuple[int, int] | None = None) -> dict[str, object]:
    """Statistics of the prepared folder ``root`` (one split or all) at full resolution (``full``) and, with
    ``input_size`` (h, w), at that size (``input``).

    Raises:
        DataError: no such folder or index, no frames, an unreadable normals or label file.
    """
    root = Path(root)
    if not root.is_dir():
        raise DataError(root, f"a prepared dataset folder with {INDEX_FILE}", "no such folder")
    frames = prepared_frames(root, split)
    if not frames:
        raise DataError(root / INDEX_FILE, f"frames{f' in split {split!r}' if split else ''}", "none")
    sizes = {"full": None, **({"input": tuple(input_size)} if input_size else {})}
    per_frame: dict[str, list] = {name: [] for name in sizes}
    masks: dict[str, list] = {name: [] for name in sizes}
    for frame in frames:
        normals, rgb = frame.normals(), frame.rgb()
        label = frame.label() if frame.has_label else None
        for name, size in sizes.items():
            n, lab = (normals, label) if size is None else resample(normals, label, size)
            image = rgb if size is None else cv2.resize(rgb, size[::-1], interpolation=cv2.INTER_AREA)
            per_frame[name].append(frame_stats(n, lab, image))
            if lab is not None:
                masks[name].append(lab == NAVIGABLE)
    result: dict[str, object] = {"path": str(root), "split": split, "frames": len(frames),
                                 "labelled_frames": sum(f.has_label for f in frames)}
    for name, size in sizes.items():
        result[name] = {"size": list(size) if size else None, "stats": summarise_frames(per_frame[name], masks[name])}
    return result


def pairs_stats(root: str | Path, input_size: tuple[int, int] | None = None) -> dict[str, object]:
    """Colour-edge and region-shape statistics of RGB + GT pairs without depth in ORFD's layout (``root``
    holding ``image_data/<name>.png`` and ``gt_image/<name>_fillcolor.png``, values 255 / 0 / 128), at full
    resolution and, with ``input_size``, resized to it as :func:`folder_stats` does (RGB area, labels nearest).

    Raises:
        DataError: no such folder, no pairs, an unreadable or unknown-valued GT.
    """
    from psvdata.io import read_png
    from psvdata.labels import decode_orfd_gt

    root = Path(root)
    images = sorted((root / "image_data").glob("*.png")) if root.is_dir() else []
    if not images:
        raise DataError(root, "RGB + GT pairs (image_data/<name>.png, gt_image/<name>_fillcolor.png)", "none")
    sizes = {"full": None, **({"input": tuple(input_size)} if input_size else {})}
    per_frame: dict[str, list] = {name: [] for name in sizes}
    masks: dict[str, list] = {name: [] for name in sizes}
    for image in images:
        rgb = read_png(image, mode="rgb")
        label = decode_orfd_gt(read_png(root / "gt_image" / f"{image.stem}_fillcolor.png", mode="gray"))
        for name, size in sizes.items():
            im, lab = rgb, label
            if size is not None:
                im = cv2.resize(rgb, size[::-1], interpolation=cv2.INTER_AREA)
                lab = cv2.resize(label, size[::-1], interpolation=cv2.INTER_NEAREST)
            nav = lab == NAVIGABLE
            per_frame[name].append({**shape_stats(nav), **colour_stats(im, nav)})
            masks[name].append(nav)
    result: dict[str, object] = {"path": str(root), "split": None, "frames": len(images),
                                 "labelled_frames": len(images)}
    for name, size in sizes.items():
        stats = summarise_frames(per_frame[name], masks[name])
        result[name] = {"size": list(size) if size else None,
                        "stats": {k: v for k, v in stats.items() if v["frames"]}}
    return result


ROW_NAMES = {
    "measured": "measured share", "bottom_nonflat": "bottom-half non-flat (label-free ground)",
    "bottom_angle_p50_deg": "bottom-half angle to ground, median (deg)",
    "bottom_angle_p90_deg": "bottom-half angle to ground, 90 % (deg)",
    "road_interior_nonflat": f"road interior (>= {INTERIOR_PX} px in) non-flat",
    **{f"nonflat_out_{lo}_{hi}": f"non-flat {lo}-{hi} px outside" for lo, hi in BANDS},
    **{f"measured_out_{lo}_{hi}": f"measured {lo}-{hi} px outside" for lo, hi in BANDS},
    **{f"kerb_within_{k}": f"kerb visible within {k} px" for k in KERB_PX},
    "kerb_chance": f"kerb chance ({CHANCE_INSET} px in, {CHANCE_PX} px)", "nav_share": "navigable share of image",
    "nav_top_row": "navigable top row / H", "nav_centroid_x": "navigable centroid x / W",
    "nav_centroid_y": "navigable centroid y / H", "nav_mean_iou": "mean pairwise IoU of GT masks",
    "colour_edge_within_5": f"colour edge within {COLOUR_PX} px (chromaticity > {COLOUR_CHROMA})",
    "colour_edge_chance": f"colour edge chance ({CHANCE_INSET} px in, {CHANCE_PX} px)",
    "colour_interior_off": f"road interior (>= {INTERIOR_PX} px in) off-colour",
}
PERCENT_KEYS = {k for k in STAT_KEYS if not k.endswith("_deg") and not k.startswith("nav_")} | {"nav_share",
                                                                                                  "nav_mean_iou"}


def format_cell(key: str, stat: dict | None) -> str:
    """One table cell: mean, and (min-max) when more than one value; percentages for shares."""
    if not stat or stat["mean"] is None:
        return "-"
    scale, fmt = (100.0, "{:.0f} %") if key in PERCENT_KEYS else (1.0, "{:.1f}" if key.endswith("_deg") else "{:.2f}")
    low, high = (fmt.format(stat[k] * scale) for k in ("min", "max"))
    text = fmt.format(stat["mean"] * scale)
    return text if low == high else f"{text} ({low.split()[0]}-{high})"


def markdown_table(folders: dict[str, dict]) -> str:
    """Markdown table of :func:`folder_stats` results by name: one column per folder and resolution, one row
    per statistic."""
    columns = [(name, res) for res in ("full", "input") for name, result in folders.items() if res in result]
    heads = [f"{name} ({'x'.join(map(str, folders[name][res]['size'])) if folders[name][res]['size'] else 'full'})"
             for name, res in columns]
    lines = ["| statistic | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|",
             "| frames (labelled) | " + " | ".join(f"{folders[n]['frames']} ({folders[n]['labelled_frames']})"
                                                  for n, _ in columns) + " |"]
    for key in STAT_KEYS:
        cells = [format_cell(key, folders[name][res]["stats"].get(key)) for name, res in columns]
        lines.append(f"| {ROW_NAMES[key]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
