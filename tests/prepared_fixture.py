"""Test helper: a tiny prepared folder written directly in the layout of :mod:`psvdata.layout`.

The scene of every frame is a simple road: a horizon row; below it flat ground whose road part is a
seeded trapezoid (narrow at the horizon, wide at the bottom) with normal (0, -1, 0) and whose
off-road part is a steep bank or wall facing the road (normal (+-0.7, 0, -0.7)); above the horizon
the invalid normal (0, 0, -1). Normals carry a little seeded noise and are renormalised.
Labels are 1 on the road, 0 elsewhere (255 on a thin band at the top, like KITTI's black area).

Other test modules (baselines, evaluation) import :func:`write_tiny_prepared` and
:func:`write_tiny_prior`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from psvdata.io import write_json, write_npy, write_png, write_text
from psvdata.labels import IGNORE
from psvdata.layout import DEPTH_SCALE, INDEX_COLUMNS, INDEX_FILE, MANIFEST_FILE, frame_path


def road_scene(size: tuple[int, int], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One synthetic frame: ``rgb`` (H, W, 3) uint8, ``normals`` (3, H, W) float32, ``label`` (H, W)
    uint8, ``depth`` (H, W) float32 metres, ``road`` (H, W) bool."""
    h, w = size
    horizon = int(round(h * rng.uniform(0.35, 0.45)))
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    centre = w * rng.uniform(0.4, 0.6)
    half_top = w * rng.uniform(0.03, 0.08)
    half_bottom = w * rng.uniform(0.35, 0.55)
    t = np.clip((rows - horizon) / max(1, h - 1 - horizon), 0.0, 1.0)
    half = half_top + (half_bottom - half_top) * t
    ground = rows >= horizon
    road = ground & (np.abs(cols - centre) <= half)
    normals = np.zeros((3, h, w), np.float64)
    normals[2] = -1.0  # above the horizon: the invalid normal
    left_bank = ground & ~road & (cols < centre)
    right_bank = ground & ~road & (cols >= centre)
    normals[:, road] = np.array([0.0, -1.0, 0.0])[:, None]
    normals[:, left_bank] = np.array([0.7071, 0.0, -0.7071])[:, None]
    normals[:, right_bank] = np.array([-0.7071, 0.0, -0.7071])[:, None]
    normals[:, ground] += rng.normal(0.0, 0.05, (3, int(ground.sum())))
    normals[:, ground] /= np.linalg.norm(normals[:, ground], axis=0, keepdims=True)
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[~ground] = (120, 170, 230)
    rgb[ground & ~road] = (60, 140, 50)
    rgb[road] = (110, 110, 110)
    rgb = np.clip(rgb.astype(np.int16) + rng.integers(-8, 9, rgb.shape), 0, 255).astype(np.uint8)
    label = road.astype(np.uint8)
    label[: max(1, h // 12)] = IGNORE
    depth = np.where(ground, 1.65 * h / np.maximum(rows - horizon + 1.0, 1.0), 0.0).astype(np.float32)
    return {"rgb": rgb, "normals": normals.astype(np.float32), "label": label, "depth": depth, "road": road}


def write_tiny_prepared(root: str | Path, n_train: int = 6, n_test: int = 3, size: tuple[int, int] = (48, 160),
                        *, seed: int = 0, labelled: bool = True) -> Path:
    """Write a prepared folder with ``n_train`` + ``n_test`` synthetic road frames of ``size`` (H, W).

    Args:
        root: folder to create (parents too).
        labelled: False writes no label files and ``has_label = False`` (a folder without labels).

    Returns:
        ``root`` as a Path.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    h, w = size
    fx = fy = float(w)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    rows = []
    for split, n in (("train", n_train), ("test", n_test)):
        for k in range(n):
            frame = f"um_{k:06d}"
            scene = road_scene(size, rng)
            paths = {m: frame_path(split, m, frame) for m in ("rgb", "depth", "normals", "label", "calib")}
            write_png(root / paths["rgb"], scene["rgb"])
            write_png(root / paths["depth"], np.round(scene["depth"] * DEPTH_SCALE).astype(np.uint16))
            write_npy(root / paths["normals"], scene["normals"])
            if labelled:
                write_png(root / paths["label"], scene["label"])
            write_json(root / paths["calib"], {"K": [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]})
            rows.append({
                "frame": frame, "split": split, "category": "um", "sequence": "", "has_label": labelled,
                "height": h, "width": w, "fx": fx, "fy": fy, "cx": cx, "cy": cy,
                "rgb": paths["rgb"], "depth": paths["depth"], "normals": paths["normals"],
                "label": paths["label"] if labelled else "", "calib": paths["calib"],
                "src_image": f"synthetic/{frame}.png", "src_depth": "", "src_label": "", "src_calib": "",
            })
    write_text(root / INDEX_FILE, pd.DataFrame(rows, columns=list(INDEX_COLUMNS)).to_csv(index=False))
    write_json(root / MANIFEST_FILE, {
        "dataset": "kitti", "generator": "tests/prepared_fixture.py", "seed": seed,
        "counts": {"train": n_train, "test": n_test}, "size": [h, w], "labelled": labelled,
    })
    return root


def write_tiny_prior(prepared: str | Path, path: str | Path, n: int = 10, seed: int = 0, a: float = 1.0) -> Path:
    """Write a Net-I prior .npy (float32 (H, W)) from up to ``n`` seeded train labels of a tiny folder:
    ``(count + a) / (n + 2a)`` with ignore pixels counted as not navigable (the spec's smoothing)."""
    from psvdata.io import read_png
    from psvdata.layout import prepared_frames

    frames = [f for f in prepared_frames(prepared, "train") if f.has_label]
    if not frames:
        raise ValueError(f"{prepared}: no labelled train frames to build a prior from")
    pick = np.random.default_rng(seed).permutation(len(frames))[:n]
    labels = [read_png(Path(prepared) / frames[i].row["label"], mode="gray") == 1 for i in pick]
    prior = (np.sum(labels, axis=0) + a) / (len(labels) + 2 * a)
    path = Path(path)
    write_npy(path, prior.astype(np.float32))
    return path


def write_tiny_psv_params(folder: str | Path, n_test: int = 2, extra_train: str = "") -> Path:
    """In ``folder``: a tiny prepared folder (4 training frames of 48x160, ``n_test`` test frames), its prior and
    a ``params.yaml`` whose KITTI dataset trains a tiny PSV-Net for 2 steps at 24x80, half the labelled
    frames held out for validation; ``extra_train``: more lines of its ``train`` section. Returns the params."""
    folder = Path(folder)
    prepared = write_tiny_prepared(folder / "prepared", n_train=4, n_test=n_test, size=(48, 160))
    prior = write_tiny_prior(prepared, folder / "prior.npy")
    params = folder / "params.yaml"
    params.write_text(
        "train:\n  common: {steps: 2, batch_size: 2, val_fraction: 0.5, monitor_frames: 0}\n"
        "  psv: {vertices: 8, net1_base: 4, net1_levels: 2, net2_base: 2, gcn_hidden: 8, gcn_blocks: 1}\n"
        f"{extra_train}datasets:\n  kitti: {{prepared: {prepared}, prior: {prior}, input_size: [24, 80]}}\n")
    return params
