"""Inputs and outputs of ``psvnet plan``: reading masks and calibrations, planning on a checkpoint's
prediction (one prepared frame, or the route's predict step), and writing the chosen primitive (JSON), its
picture (PNG) and a route's GIF + CSV."""

from __future__ import annotations

import dataclasses
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from PIL import Image

from psvdata.config import to_dict
from psvdata.errors import DataError
from psvdata.io import atomic_path, read_json, read_png, write_json, write_png, write_text
from psvdata.readers.kitti import read_kitti_calib
from psvnet.metrics import navigable
from psvnet.planner.config import PlannerConfig
from psvnet.planner.figure import plan_figure
from psvnet.planner.plan import Goal, Planner, PlanResult, make_planner
from psvnet.planner.route import CSV_COLUMNS, Predictor, RouteResult
from psvnet.planner.world import RouteConfig

PLAN_JSON = "plan.json"
PLAN_PNG = "plan.png"
ROUTE_GIF = "route.gif"
ROUTE_CSV = "route.csv"
ROUTE_JSON = "route.json"
CONFIG_JSON = "config.json"


def read_mask(path: str | Path) -> np.ndarray:
    """(H, W) bool navigable mask from an 8-bit grey PNG.

    Decision: a prepared label (values within {0, 1, 255}, 1 present) is navigable where 1 (255 = ignore is
    not navigable); any other PNG is navigable where its value is >= 128 (0 / 255 masks, probabilities x 255).
    """
    mask = read_png(path, mode="gray")
    values = np.unique(mask)
    if set(values.tolist()) <= {0, 1, 255} and 1 in values:
        return mask == 1
    return mask >= 128


def read_calib(path: str | Path) -> dict[str, Any]:
    """A prepared calib JSON (``psvdata.layout``) or a KITTI calib ``.txt``, as arrays."""
    path = Path(path)
    if path.suffix == ".txt":
        calib = read_kitti_calib(path)
        matrices = {f.name: getattr(calib, f.name) for f in dataclasses.fields(calib)}
        return {"K": calib.K, **{k: v for k, v in matrices.items() if v is not None}}
    raw = read_json(path)
    if not isinstance(raw, dict):
        raise DataError(path, "a calibration JSON object with 'K'", type(raw).__name__)
    return {k: np.asarray(v, np.float64) if isinstance(v, list) else v for k, v in raw.items()}


@dataclass(frozen=True)
class PlanInput:
    """What one planning step runs on: the mask, an optional picture, the camera and where they came from."""

    mask: np.ndarray
    image: np.ndarray | None
    calib: dict[str, Any] | None
    calib_size: tuple[int, int] | None
    source: dict[str, Any]


def input_from_checkpoint(checkpoint: str | Path, prepared: str | Path, split: str, frame: str | None,
                          threshold: float = 0.5) -> PlanInput:
    """Predict the navigable mask of one prepared frame with a trained method.

    Args:
        checkpoint: ``psvnet train`` checkpoint.
        prepared: prepared folder; ``split`` / ``frame`` select the frame (first frame of the split when None).
        threshold: navigable where the predicted probability exceeds it.
    """
    import torch

    from psvnet.checkpoint import load_method
    from psvnet.data import PreparedDataset

    method, ckpt = load_method(checkpoint)
    dataset = PreparedDataset(prepared, split, method.input_size)
    names = [f.frame for f in dataset.frames]
    if not names:
        raise DataError(Path(prepared), f"frames in split {split!r}", "none")
    if frame is None:
        frame = names[0]
    if frame not in names:
        raise DataError(Path(prepared), f"frame {frame!r} in split {split!r}", f"{len(names)} frames "
                        f"({', '.join(names[:5])}{', ...' if len(names) > 5 else ''})")
    i = names.index(frame)
    sample = dataset[i]
    batch = {k: v.unsqueeze(0) for k, v in sample.items()}
    with torch.no_grad():
        prob = method.predict(batch)["prob"][0].float().cpu().numpy()
    rgb = (sample["rgb"].numpy().transpose(1, 2, 0) * 255.0 + 0.5).astype(np.uint8)
    row = dataset.frames[i].row
    shape = (int(row["height"]), int(row["width"]))
    return PlanInput(navigable(prob, threshold), rgb, dataset.frames[i].calib(), shape,
                     {"checkpoint": str(checkpoint), "method": ckpt["method"], "prepared": str(prepared),
                      "split": split, "frame": frame, "threshold": threshold})


def route_predictor(checkpoint: str | Path, threshold: float = 0.5) -> tuple[Predictor, dict[str, Any]]:
    """The route's predict step with a trained method (on the CPU), resampled as ``psvnet predict`` does.

    Each frame's RGB (H, W, 3) uint8 is area-resized to the method's input size (float [0, 1]) and its
    normals (3, H, W) averaged over the measured ones (:func:`psvnet.resample.resize_normals`, clipped
    to [-1, 1]), batched as ``psvnet.data`` does (unlabelled: label all 255, ``has_label`` False, index
    0) and predicted; the prediction comes back to (H, W) by :func:`psvnet.resample.at_original_size`
    (PSV-Net: the polyline rendered at the frame's size; other methods: the probability upsampled).
    Torch runs on one thread: at route input sizes its intra-op threads cost more than they save
    (measured per prediction at 128x416: 11.6 ms on 1 thread, 16.2 ms on 2).

    Args:
        checkpoint: ``psvnet train`` checkpoint.
        threshold: navigable where the probability at (H, W) exceeds it (:func:`psvnet.metrics.navigable`).

    Returns:
        (predictor, source record for ``route.json``).
    """
    import cv2
    import torch

    from psvdata.labels import IGNORE
    from psvnet.checkpoint import load_method
    from psvnet.resample import at_original_size, resize_normals

    torch.set_num_threads(1)
    method, ckpt = load_method(checkpoint)
    h, w = method.input_size

    def predict(rgb: np.ndarray, normals: np.ndarray) -> np.ndarray:
        size = rgb.shape[:2]
        image = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        nrm = np.clip(resize_normals(normals, (h, w)), -1.0, 1.0)
        batch = {"rgb": torch.from_numpy(image.transpose(2, 0, 1).copy())[None],
                 "normals": torch.from_numpy(nrm)[None],
                 "label": torch.full((1, h, w), IGNORE, dtype=torch.int64),
                 "has_label": torch.tensor([False]), "index": torch.tensor([0], dtype=torch.int64)}
        with torch.no_grad():
            pred = method.predict(batch)
        prob = pred["prob"][0].float().cpu().numpy()
        polyline = pred["polyline"][0].cpu().numpy() if "polyline" in pred else None
        full, _ = at_original_size(method, prob, polyline, size, (h, w), "resize")
        return navigable(full, threshold)

    return predict, {"checkpoint": str(checkpoint), "method": ckpt["method"], "input_size": [h, w],
                     "threshold": threshold}


def plan_input(config: PlannerConfig, item: PlanInput, goal: Goal) -> tuple[Planner, PlanResult]:
    """Build the planner for the input's camera and plan once; returns (planner, result)."""
    planner = make_planner(config, item.mask.shape, item.calib, item.calib_size,
                           source=str(item.source.get("calib", "calib")))
    return planner, planner.plan(item.mask, goal)


def write_plan(out: str | Path, config: PlannerConfig, item: PlanInput, goal: Goal, planner: Planner,
               result: PlanResult) -> dict[str, Any]:
    """Write ``plan.json`` (chosen primitive, per-arc costs, goal, source, camera), ``plan.png`` and
    ``config.json`` into ``out``; returns the JSON written."""
    out = Path(out)
    record = {**result.to_dict(), "goal": goal.to_dict(), "source": item.source,
              "image_size": list(item.mask.shape), "camera_P": planner.camera.P.tolist()}
    write_json(out / PLAN_JSON, record)
    write_png(out / PLAN_PNG, plan_figure(item.image, item.mask, planner, result, goal))
    write_json(out / CONFIG_JSON, {"planner": to_dict(config)})
    return record


def write_route(out: str | Path, planner_config: PlannerConfig, route_config: RouteConfig, result: RouteResult,
                frame_ms: int = 200, source: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write ``route.gif`` (one picture per frame), ``route.csv`` (one row per frame), ``route.json`` (summary,
    with ``source`` under ``"predictor"`` when given) and ``config.json`` into ``out``; returns the summary."""
    out = Path(out)
    table = pd.DataFrame(result.rows, columns=list(CSV_COLUMNS))
    write_text(out / ROUTE_CSV, table.to_csv(index=False, float_format="%.4f"))
    if result.frames:
        images = [Image.fromarray(f) for f in result.frames]
        buffer = io.BytesIO()
        images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=frame_ms, loop=0)
        with atomic_path(out / ROUTE_GIF) as tmp:
            tmp.write_bytes(buffer.getvalue())
    summary = result.summary()
    if source is not None:
        summary["predictor"] = source
    write_json(out / ROUTE_JSON, summary)
    write_json(out / CONFIG_JSON, {"planner": {**to_dict(planner_config), "route": to_dict(route_config)}})
    return summary
