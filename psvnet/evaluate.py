"""Evaluate a trained checkpoint on one split of a prepared folder (model-spec section 5).

Per frame: the method's navigable probability at its input size is brought back to the label's original
resolution by :func:`psvnet.resample.at_original_size`, exactly as ``psvnet predict`` writes its masks (a
polyline, PSV-Net's default head, is rendered as the hard mask at that resolution; other heads:
:func:`~psvnet.resample.to_label_size`, bilinear upsampling of the fed box; with ``fit = bottom_crop``
the pixels above the fed bottom band are predicted non-navigable, probability 0; this is the decided
ORFD handling for KITTI-trained networks: score at ORFD's full label resolution, never shrinking the
evaluated area), thresholded by the one decision rule :func:`psvnet.metrics.navigable` (``prob > 0.5``,
ties not navigable), and counted over the valid pixels (:mod:`psvnet.metrics`). The same probability map
feeds the KITTI benchmark scores (MaxF, AP) in the perspective view and, when every frame's calib holds
``P2``, ``R0_rect`` and ``Tr_cam_to_road``, in the bird's-eye view (prediction and label both resampled
into the BEV grid of :mod:`psvdata.geometry.bev`; BEV cells outside the image are ignored).

Outputs (paths derived from ``out``):
    ``out``                       metrics.json (flat: ``dvc metrics show``), see :func:`evaluate`
    ``<stem>_per_image.csv``      frame, tp, fp, fn, tn, iou, accuracy, precision, recall, f
    ``<stem>_pr.csv``             threshold, precision/recall per view (the KITTI P/R curves)
    ``<stem>_history.csv``        the checkpoint's training curves (psvnet/train.py's history.csv rows)
    ``examples_dir/<frame>_{rgb,label,normals,prob}.png`` + ``<frame>.json`` (polyline at the
    original size) for the first ``examples`` frames of the split (qualitative figures).

Reruns (decision): before the checkpoint is read, the outputs of an earlier evaluation into ``out`` are
removed (:func:`remove_outputs`), so a failed run leaves no earlier metrics that look like its result.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from torch.utils.data import DataLoader
from tqdm import tqdm

from psvdata.config import to_dict
from psvdata.errors import DataError
from psvdata.geometry.bev import BevPixelMap, to_bev
from psvdata.io import write_json, write_png, write_text
from psvdata.labels import IGNORE
from psvdata.layout import INDEX_FILE, PreparedFrame, read_label
from psvnet.checkpoint import load_method
from psvnet.data import PreparedDataset, parse_splits
from psvnet.diagnose import Diagnostics
from psvnet.export.bev import devkit_pixel_map
from psvnet.metrics import (
    COUNT_NAMES,
    METRIC_NAMES,
    N_THRESHOLDS,
    collapse_reason,
    confusion_counts,
    kitti_scores,
    metrics_from_counts,
    navigable,
    quantise,
    reduce_counts,
    threshold_counts,
)
from psvnet.predict import check_head
from psvnet.resample import at_original_size, crop_box, to_original

SCHEMA = "psvnet.metrics/1"
BEV_CALIB_KEYS = ("P2", "R0_rect", "Tr_cam_to_road")


@dataclass(frozen=True)
class EvaluateConfig:
    """Parameters of ``psvnet evaluate`` (params.yaml section ``evaluate``).

    Attributes:
        split: split of the prepared folder to score.
        head: sub-network to evaluate (PSV-Net ``net2`` / ``net1``); None = the method's default.
        fit: how frames are brought to the network input size (``resize`` or ``bottom_crop``).
        threshold: a pixel is navigable when its probability is > threshold (ties are not).
        batch_size: frames per forward pass.
        examples: save prediction examples for the first N frames of the split.
        kitti_bev: also score in the bird's-eye view when the calib allows.
        device: torch device for inference.
        data_source: ``synthetic``, ``real`` or ``unknown``: which data produced the numbers (reports).
        diagnose: add :mod:`psvnet.diagnose`'s figures (does the prediction follow the scene?).
        frames: score only these frames of the split (empty: all of them); ``psvnet departures`` scores a
            run's validation frames (``val_frames`` of its ``config.json``) this way, never the test split.
    """

    split: str = "test"
    head: str | None = None
    fit: Literal["resize", "bottom_crop"] = "resize"
    threshold: float = 0.5
    batch_size: int = 4
    examples: int = 3
    kitti_bev: bool = True
    device: str = "cpu"
    data_source: Literal["synthetic", "real", "unknown"] = "unknown"
    diagnose: bool = True
    frames: tuple[str, ...] = ()


def side_paths(out: str | Path) -> dict[str, Path]:
    """Paths written beside ``out``: ``per_image`` CSV, ``pr`` CSV, default ``examples`` folder."""
    out = Path(out)
    return {"per_image": out.with_name(out.stem + "_per_image.csv"), "pr": out.with_name(out.stem + "_pr.csv"),
            "history": out.with_name(out.stem + "_history.csv"), "examples": out.with_name(out.stem + "_examples")}


EXAMPLE_SUFFIXES = ("_rgb.png", "_normals.png", "_prob.png", "_label.png")


def remove_outputs(out: str | Path, examples_dir: str | Path | None = None) -> list[Path]:
    """Remove what an earlier evaluation into ``out`` wrote (``out``, its :func:`side_paths` files and its
    examples), so a failed run leaves no earlier result beside its arguments; returns the removed paths.

    The default ``<stem>_examples`` folder belongs to ``out`` and goes whole; from a given ``examples_dir``
    only the example files go (``<frame>_rgb.png`` and its partners, ``<frame>.json``).
    """
    out = Path(out)
    paths = side_paths(out)
    removed = [p for p in (out, paths["per_image"], paths["pr"], paths["history"]) if p.is_file()]
    examples = Path(examples_dir) if examples_dir is not None else paths["examples"]
    if examples_dir is None and examples.is_dir():
        removed.append(examples)
        shutil.rmtree(examples)
    elif examples.is_dir():
        frames = {p.name[: -len("_rgb.png")] for p in examples.glob("*_rgb.png")}
        removed += [examples / f"{frame}{suffix}" for frame in sorted(frames) for suffix in (*EXAMPLE_SUFFIXES, ".json")
                    if (examples / f"{frame}{suffix}").is_file()]
    for path in removed:
        if path.is_file():
            path.unlink()
    return removed


def normals_image(normals: np.ndarray) -> np.ndarray:
    """(3, H, W) unit normals in [-1, 1] -> (H, W, 3) uint8 picture ``(n + 1) / 2 * 255``."""
    return np.rint((np.clip(normals, -1, 1).transpose(1, 2, 0) + 1.0) * 127.5).astype(np.uint8)


class BevScorer:
    """Per-threshold counts in the KITTI bird's-eye view (800 x 400 cells of 5 cm, the image pixel of each
    cell as the devkit's ``transform2BEV`` picks it, :func:`psvnet.export.bev.devkit_pixel_map`, the
    lookup of ``psvnet export kitti-benchmark``); BEV maps are cached per calibration and image size.
    Cells that fall outside the image are ignored, like the devkit's black (not evaluated) area."""

    def __init__(self) -> None:
        self._maps: dict[bytes, BevPixelMap] = {}

    def __call__(self, calib: dict[str, np.ndarray], prob: np.ndarray, label: np.ndarray) -> np.ndarray:
        """(256, 4) threshold counts (see :func:`psvnet.metrics.threshold_counts`) of one frame in BEV.

        Args:
            calib: the frame's calib with ``P2``, ``R0_rect``, ``Tr_cam_to_road``.
            prob: (H, W) navigable probability at the label's size, float or quantised uint8.
            label: (H, W) uint8 label 1 / 0 / 255.
        """
        q = prob if prob.dtype == np.uint8 else quantise(prob)
        key = b"".join(np.asarray(calib[k], np.float64).tobytes() for k in BEV_CALIB_KEYS) + repr(label.shape).encode()
        if key not in self._maps:
            self._maps[key] = devkit_pixel_map(calib["P2"], calib["R0_rect"], calib["Tr_cam_to_road"],
                                               label.shape[0], label.shape[1])
        pixel_map = self._maps[key]
        return threshold_counts(to_bev(q, pixel_map), to_bev(label, pixel_map, fill=IGNORE))


def _scores_without_curve(scores: dict) -> dict:
    return {k: v for k, v in scores.items() if k != "curve"}


def check_inputs(ckpt: dict[str, Any], checkpoint: str | Path, prepared: str | Path, dataset: str,
                 config: EvaluateConfig) -> None:
    """Refuse what would score silently wrong: an unknown dataset, a prepared folder whose manifest names
    another dataset or an unfinished conversion, a head the checkpoint's method does not have, labelled
    frames whose label file is missing.

    Raises:
        DataError: naming the file (checkpoint, manifest, index or label), expected and found.
    """
    from psvdata.layout import MANIFEST_FILE, load_index, load_manifest
    from psvdata.readers import DATASETS

    prepared = Path(prepared)
    if dataset not in DATASETS:
        raise DataError(prepared, f"--dataset one of {list(DATASETS)}", repr(dataset))
    check_head(ckpt, config.head, checkpoint)
    if (prepared / MANIFEST_FILE).is_file():
        manifest = load_manifest(prepared)
        if manifest.get("dataset", dataset) != dataset:
            raise DataError(prepared / MANIFEST_FILE, f"a prepared folder of dataset {dataset!r} (--dataset)",
                            f"dataset {manifest['dataset']!r}", "pass the dataset the folder was converted from")
        if manifest.get("status", "complete") != "complete":
            raise DataError(prepared / MANIFEST_FILE, "a complete conversion", f"status {manifest['status']!r}",
                            "rerun psvdata convert")
    index = pd.concat([load_index(prepared, split) for split in parse_splits(config.split)])
    labels = [prepared / p for p, has in zip(index["label"], index["has_label"], strict=True) if has and p]
    missing = [p for p in labels if not p.is_file()]
    if missing:
        raise DataError(missing[0], "the label of every labelled frame (index.csv)",
                        f"no such file ({len(missing)} of {len(labels)} labels missing)",
                        "rerun psvdata convert on the raw tree")


TRUTH_HINT = "an exact label is written by `psvdata synth --truth`; rerun it"


def truth_labels(truth: str | Path, frames: list[PreparedFrame]) -> dict[str, Path]:
    """The synthetic generator's exact label of each prepared frame: ``truth/<rel>_label.png`` for the
    ``truth.json`` frame ``rel`` (``<group>/<stem>``) whose name the frame carries (``<group>_<stem>``, as the
    INDOOR converter names frames, or ``<stem>``) -> {frame: path}.

    Raises:
        DataError: no ``truth.json``, or a frame with no truth label.
    """
    from psvdata.io import read_json

    index = Path(truth) / "truth.json"
    if not index.is_file():
        raise DataError(index, "the truth index psvdata synth writes beside its exact labels", "no such file")
    names: dict[str, Path] = {}
    for rel in read_json(index).get("frames", []):
        for name in (rel.replace("/", "_"), Path(rel).name):
            names.setdefault(name, Path(truth) / f"{rel}_label.png")
    missing = [f.frame for f in frames if f.frame not in names or not names[f.frame].is_file()]
    if missing:
        raise DataError(index, "a truth label for every frame scored", f"none for {', '.join(missing[:3])}"
                        + (f" and {len(missing) - 3} more" if len(missing) > 3 else ""))
    return {f.frame: names[f.frame] for f in frames}


def evaluate(checkpoint: str | Path, prepared: str | Path, dataset: str, out: str | Path,
             config: EvaluateConfig = EvaluateConfig(), examples_dir: str | Path | None = None,
             truth: str | Path | None = None) -> dict[str, Any]:
    """Score a checkpoint on one split and write metrics.json, the per-image CSV and the P/R CSV.

    Args:
        checkpoint: ``model.pt`` written by ``psvnet train``.
        prepared: prepared folder of the test dataset (``psvdata convert --out``).
        dataset: name of the test dataset (``kitti``, ``cityscapes``, ``orfd``, ``indoor``).
        out: metrics.json path.
        config: evaluation parameters.
        examples_dir: where prediction examples go (default ``<stem>_examples`` beside ``out``).
        truth: score against the synthetic generator's exact labels in this folder (:func:`truth_labels`)
            instead of the prepared labels: the synthetic INDOOR set, whose prepared frames carry none.

    Returns:
        The metrics dict written to ``out``: ``schema``, ``method``, ``train_dataset``,
        ``test_dataset``, ``split``, ``label_fraction``, ``head``, ``fit``, ``checkpoint``,
        ``prepared``, ``labels_from`` (``prepared`` or the truth folder), ``data_source``,
        ``n_images`` (labelled frames scored), ``n_unlabelled``,
        ``per_image`` {metric: {mean, std, n}}, ``pooled`` {metric: value}, ``kitti``
        {``perspective``: {maxF, AP, precision, recall, threshold}, ``bev``: same or None},
        ``examples_dir`` (relative to ``out``'s folder), ``predicted_positive_share``, ``collapsed`` and
        ``collapse_reason`` (:func:`psvnet.metrics.collapse_reason`), ``training`` (the run's summary
        from the checkpoint, :func:`psvnet.train_monitor.training_summary`; None for the prior head) and the
        resolved ``config``, ``diagnostics`` (:class:`psvnet.diagnose.Diagnostics`, with ``diagnose``). A split
        without any label yields None metrics (only examples are useful then, e.g. INDOOR).
    """
    out = Path(out)
    paths = side_paths(out)
    if out.resolve() == Path(checkpoint).resolve():
        raise DataError(out, "a metrics.json path for --out", "the checkpoint itself", "choose another --out")
    remove_outputs(out, examples_dir)  # a failure below leaves no earlier result looking current
    method, ckpt = load_method(checkpoint, map_location=config.device)
    check_inputs(ckpt, checkpoint, prepared, dataset, config)
    input_size = (int(ckpt["input_size"][0]), int(ckpt["input_size"][1]))
    data = PreparedDataset(prepared, config.split, input_size, fit=config.fit)
    if config.frames:
        missing = sorted(set(config.frames) - {f.frame for f in data.frames})
        if missing:
            raise DataError(Path(prepared) / INDEX_FILE, f"frames {', '.join(config.frames)} in split {config.split!r}",
                            f"no frame {', '.join(missing)}")
        data.frames = [f for f in data.frames if f.frame in set(config.frames)]
    if len(data) == 0:
        raise DataError(Path(prepared) / INDEX_FILE, f"frames in split {config.split!r}", "none")
    exact = truth_labels(truth, data.frames) if truth is not None else {}
    head = config.head if config.head is not None else method.default_head
    n_examples = min(config.examples, len(data))
    examples = Path(examples_dir) if examples_dir is not None else paths["examples"]
    calibs = [frame.calib() for frame in data.frames] if config.kitti_bev else []
    bev = BevScorer() if calibs and all(all(k in c for k in BEV_CALIB_KEYS) for c in calibs) else None

    rows, counts, persp_curve = [], [], np.zeros((N_THRESHOLDS, 4), np.int64)
    bev_curve = np.zeros((N_THRESHOLDS, 4), np.int64)
    loader = DataLoader(data, batch_size=config.batch_size, shuffle=False)
    n_unlabelled = 0
    diagnostics = Diagnostics(method) if config.diagnose else None
    try:  # a frame that fails part-way (damaged normals, a bad label) leaves none of the earlier frames' examples
        with tqdm(total=len(data), desc=f"evaluate {ckpt['method']} on {dataset}/{config.split}", unit="frame") as bar:
            for batch in loader:
                batch = {k: v.to(config.device) for k, v in batch.items()}
                pred = method.predict(batch, head=config.head)
                probs = pred["prob"].detach().float().cpu().numpy()
                polylines = pred.get("polyline")
                if diagnostics is not None:
                    diagnostics.add(batch, pred["prob"])
                for j, i in enumerate(batch["index"].tolist()):
                    frame: PreparedFrame = data.frames[i]
                    shape = (int(frame.row["height"]), int(frame.row["width"]))
                    polyline = None if polylines is None else polylines[j].detach().cpu().numpy()
                    prob, _ = at_original_size(method, probs[j], polyline, shape, input_size, config.fit)
                    label = (read_label(exact[frame.frame], TRUTH_HINT) if exact else
                             frame.label() if frame.has_label else None)
                    if label is not None:
                        if label.shape != shape:
                            raise DataError(Path(prepared) / frame.row["label"],
                                            f"a label of shape {shape} (index.csv)", f"shape {label.shape}")
                        c = confusion_counts(navigable(prob, config.threshold), label)
                        counts.append(c)
                        rows.append([frame.frame, *c.tolist()])
                        q = quantise(prob)
                        persp_curve += threshold_counts(q, label)
                        if bev is not None:
                            bev_curve += bev(calibs[i], q, label)
                    else:
                        n_unlabelled += 1
                    if i < n_examples:
                        poly = None if polylines is None else polylines[j].detach().cpu().numpy()
                        _save_example(examples, frame, prob, label, poly, shape, input_size, config, ckpt, dataset,
                                      head)
                bar.update(len(probs))
    except BaseException:
        remove_outputs(out, examples_dir)
        raise

    counts_arr = np.asarray(counts, np.int64).reshape(-1, 4)
    collapse = collapse_reason(counts_arr) if counts else None
    persp = kitti_scores(persp_curve) if counts else None
    bev_scores = kitti_scores(bev_curve) if counts and bev is not None else None
    result: dict[str, Any] = {
        "schema": SCHEMA,
        "method": ckpt["method"],
        "train_dataset": ckpt.get("dataset"),
        "test_dataset": dataset,
        "split": config.split,
        "label_fraction": _fraction(ckpt),
        "head": head,
        "fit": config.fit,
        "checkpoint": str(checkpoint),
        "prepared": str(prepared),
        "labels_from": str(truth) if truth is not None else "prepared",
        "data_source": config.data_source,
        "n_images": len(counts),
        "n_unlabelled": n_unlabelled,
        "per_image": reduce_counts(counts_arr, "per_image") if counts else None,
        "pooled": reduce_counts(counts_arr, "pooled") if counts else None,
        "kitti": None if persp is None else {
            "perspective": _scores_without_curve(persp),
            "bev": None if bev_scores is None else _scores_without_curve(bev_scores),
        },
        "examples_dir": os.path.relpath(examples, out.parent) if n_examples else None,
        "n_examples": n_examples,
        "predicted_positive_share": _positive_share(counts_arr) if counts else None,
        "collapsed": collapse is not None,
        "collapse_reason": collapse,
        "training": None if head == "prior" else ckpt.get("training"),
        "diagnostics": None if diagnostics is None else diagnostics.result(),
        "config": to_dict(config),
    }
    per_image = pd.DataFrame(rows, columns=["frame", *COUNT_NAMES])
    for name, values in metrics_from_counts(counts_arr).items():
        per_image[name] = values
    write_text(paths["per_image"], per_image[["frame", *COUNT_NAMES, *METRIC_NAMES]].to_csv(index=False))
    pr = pd.DataFrame({"threshold": np.arange(N_THRESHOLDS) / (N_THRESHOLDS - 1.0)})
    for view, scores in (("perspective", persp), ("bev", bev_scores)):
        if scores is not None:
            pr[f"precision_{view}"] = scores["curve"]["precision"]
            pr[f"recall_{view}"] = scores["curve"]["recall"]
    write_text(paths["pr"], pr.to_csv(index=False))
    history = [] if head == "prior" else ckpt.get("history") or []
    write_text(paths["history"], pd.DataFrame(history).to_csv(index=False))
    write_json(out, result)
    miou = result["per_image"]["iou"]["mean"] if counts else None
    tqdm.write(f"evaluate: {result['method']} ({result['train_dataset']}, {result['label_fraction']} labels, "
               f"head {head}) on {dataset}/{config.split}: {len(counts)} images, mIoU "
               f"{'n/a' if miou is None else f'{miou:.3f}'}{f' (COLLAPSED: {collapse})' if collapse else ''} -> {out}")
    return result


def _save_example(folder: Path, frame: PreparedFrame, prob: np.ndarray, label: np.ndarray | None,
                  polyline: np.ndarray | None, shape: tuple[int, int], input_size: tuple[int, int],
                  config: EvaluateConfig, ckpt: dict[str, Any], dataset: str, head: str | None) -> None:
    """Write one prediction example (RGB, label, normals picture, probability PNG and a JSON)."""
    name = frame.frame
    write_png(folder / f"{name}_rgb.png", frame.rgb())
    write_png(folder / f"{name}_normals.png", normals_image(frame.normals()))
    write_png(folder / f"{name}_prob.png", quantise(prob))
    if label is not None:
        write_png(folder / f"{name}_label.png", label)
    box = crop_box(shape[0], shape[1], input_size, config.fit)
    poly = None if polyline is None else to_original(polyline, input_size, box)
    write_json(folder / f"{name}.json", {
        "frame": name, "method": ckpt["method"], "train_dataset": ckpt.get("dataset"), "test_dataset": dataset,
        "label_fraction": _fraction(ckpt), "head": head, "fit": config.fit,
        "height": shape[0], "width": shape[1], "input_size": list(input_size),
        "crop_box": list(box),
        "has_label": label is not None,
        "polyline": None if poly is None else poly.round(3).tolist(),
    })


def _positive_share(counts: np.ndarray) -> float:
    """Share of the valid pixels predicted navigable, from (N, 4) counts summed over the split."""
    tp, fp, fn, tn = counts.sum(axis=0).tolist()
    return (tp + fp) / max(1, tp + fp + fn + tn)


def _fraction(ckpt: dict[str, Any]) -> float | None:
    value = ckpt.get("label_fraction")
    return None if value is None else float(value)
