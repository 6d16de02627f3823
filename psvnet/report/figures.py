"""Figures of the report (matplotlib, Agg canvas, no pyplot state): label-efficiency curves,
training curves, qualitative grids, the data-flow figure and INDOOR examples. Collapsed and
unconverged evaluations (:func:`psvnet.report.collect.run_flags`) are marked, never hidden. Every
figure is written even when its inputs are missing (then it says what is missing), so that
``dvc.yaml`` can declare it as an output.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from psvdata.io import atomic_path, read_png
from psvdata.labels import IGNORE, IGNORE_COLOUR, NAVIGABLE, NAVIGABLE_COLOUR, NON_NAVIGABLE_COLOUR
from psvnet.metrics import navigable
from psvnet.predict import overlay_image
from psvnet.report.collect import (
    DATASET_NAMES,
    METHOD_LETTERS,
    METHOD_NAMES,
    PRIOR,
    PSV_METHODS,
    ROW_NAMES,
    RunKey,
    examples_dir,
    history,
    key_for,
    percent,
    percent_text,
    run_flags,
    trained,
)
from psvnet.report.tables import flag_names, marked

POLYLINE_COLOUR = (1.0, 0.9, 0.0)
FLAG_STYLE = {"collapsed": {"marker": "x", "color": "red", "markersize": 10, "markeredgewidth": 2},
              "unconverged": {"marker": "s", "color": "darkorange", "markersize": 11, "markerfacecolor": "none",
                              "markeredgewidth": 1.5},
              "frame-independent": {"marker": "D", "color": "purple", "markersize": 12, "markerfacecolor": "none",
                                    "markeredgewidth": 1.2}}  # drawn over the point of a flagged evaluation
MAX_PANEL_WIDTH = 480  # pixels: panels are downsampled to this width before drawing


def save_figure(fig: Figure, path: str | Path, dpi: int) -> None:
    """Atomically write a figure as PNG."""
    FigureCanvasAgg(fig)
    with atomic_path(path, suffix=".png.tmp") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")


def message_figure(path: str | Path, title: str, lines: list[str], dpi: int) -> None:
    """A figure that only says why it is empty (which inputs are missing)."""
    fig = Figure(figsize=(8, 0.6 + 0.3 * len(lines)), layout="constrained")
    ax = fig.add_subplot()
    ax.axis("off")
    ax.set_title(title)
    ax.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", family="monospace", fontsize=8, transform=ax.transAxes)
    save_figure(fig, path, dpi)


def label_efficiency(frame: pd.DataFrame, dataset: str, methods: tuple[str, ...], fractions: tuple[float, ...],
                     path: str | Path, dpi: int) -> None:
    """mIoU (mean ± std over images) against % labels, one line per method, the prior alone as a
    horizontal dashed line; collapsed points get a red x, unconverged ones an orange square.

    The x axis places the label fractions at equal spacing (0, 1, 30, 100 % are far from linear);
    baselines at 0% are untrained networks: drawn with hollow markers.
    """
    fig = Figure(figsize=(5.5, 3.8), layout="constrained")
    ax = fig.add_subplot()
    xs = np.arange(len(fractions))
    pcts = [percent(f) for f in fractions]
    legend_flags: set[str] = set()
    for method in methods:
        rows = frame[(frame["method"] == method) & frame["present"]].set_index("label_percent")
        pos = [i for i, p in enumerate(pcts) if p in rows.index]
        if not pos:
            continue
        mean = np.array([rows.loc[pcts[i], "miou_mean"] for i in pos], float)
        std = np.array([rows.loc[pcts[i], "miou_std"] for i in pos], float)
        line = ax.errorbar(xs[pos], mean, yerr=std, marker="o", capsize=3, label=METHOD_NAMES.get(method, method))
        if method not in PSV_METHODS and pcts[pos[0]] == 0.0:
            ax.plot(xs[pos[0]], mean[0], marker="o", markersize=9, markerfacecolor="white",
                    color=line.lines[0].get_color(), linestyle="none")
        for i, value in zip(pos, mean, strict=True):
            for flag in flag_names(rows.loc[pcts[i]]):
                ax.plot(xs[i], value, linestyle="none", label=flag if flag not in legend_flags else "_nolegend_",
                        **FLAG_STYLE[flag])
                legend_flags.add(flag)
    prior = frame[(frame["method"] == PRIOR) & frame["present"]]
    if not prior.empty:
        ax.axhline(float(prior["miou_mean"].iloc[0]), linestyle="--", color="0.35", linewidth=1.2,
                   label=marked(ROW_NAMES[PRIOR], flag_names(prior.iloc[0])))
    ax.set_xticks(xs, [f"{percent_text(p)}%" for p in pcts])
    ax.set_xlabel("training labels")
    ax.set_ylabel("mIoU (mean ± std over test images)")
    ax.set_ylim(-0.03, 1.03)  # room for the marks of a collapsed run at 0 or 1
    ax.grid(alpha=0.3)
    name = DATASET_NAMES.get(dataset, dataset)
    ax.set_title(f"Label efficiency on {name} (hollow: untrained baseline at 0%; dashed: prior alone)", fontsize=9)
    if ax.lines:
        ax.legend(loc="lower right", fontsize=8)
    else:
        ax.text(0.5, 0.5, f"no {name} evaluations found", ha="center", transform=ax.transAxes)
    save_figure(fig, path, dpi)


def training_curves(evals: dict[RunKey, dict], datasets: tuple[str, ...], methods: tuple[str, ...],
                    fractions: tuple[float, ...], path: str | Path, dpi: int) -> list[str]:
    """Grid (one row per dataset, one column per method) of each run's validation IoU against the
    optimiser step (solid, one line per label fraction) and its train loss (dotted, right axis), read
    from the ``_history.csv`` beside each metrics file. Untrained, missing and curve-less runs are
    written in the panel; a collapsed or unconverged run is named so in the legend and marked at its
    last validation point. Returns notes on trained runs without a curve.
    """
    fig = Figure(figsize=(4.4 * max(1, len(methods)), 3.3 * max(1, len(datasets))), layout="constrained")
    axes = fig.subplots(max(1, len(datasets)), max(1, len(methods)), squeeze=False)
    notes = []
    for r, dataset in enumerate(datasets):
        for c, method in enumerate(methods):
            ax = axes[r, c]
            loss_ax = ax.twinx()
            said = []
            for i, fraction in enumerate(fractions):
                key = key_for(method, dataset, dataset, fraction)
                metrics = evals.get(key)
                tag = f"{percent_text(percent(fraction))}%"
                if metrics is None or trained(metrics) is False:
                    said.append(f"{tag}: {'missing' if metrics is None else 'untrained'}")
                    continue
                curve = history(metrics)
                if curve is None:
                    said.append(f"{tag}: no training curve")
                    notes.append(f"training curves: {key.describe()} has no training curve")
                    continue
                flags = list(run_flags(metrics))
                colour = f"C{i}"
                if "loss" in curve:
                    loss_ax.plot(curve["step"], curve["loss"], linestyle=":", color=colour)
                val = curve.dropna(subset=["val_iou"]) if "val_iou" in curve else curve.iloc[:0]
                if val.empty:
                    said.append(f"{tag}: no validation curve")
                    continue
                ax.plot(val["step"], val["val_iou"], marker="o", markersize=3, color=colour, label=marked(tag, flags))
                for flag in flags:
                    ax.plot(val["step"].iloc[-1], val["val_iou"].iloc[-1], linestyle="none", **FLAG_STYLE[flag])
            ax.set_ylim(0.0, 1.0)
            ax.grid(alpha=0.3)
            ax.set_title(f"{METHOD_NAMES.get(method, method)} on {DATASET_NAMES.get(dataset, dataset)}", fontsize=9)
            ax.set_xlabel("optimiser step", fontsize=8)
            ax.set_ylabel("validation IoU (solid)", fontsize=8)
            loss_ax.set_ylabel("train loss (dotted)", fontsize=8)
            if said:
                ax.text(0.02, 0.98, "\n".join(said), va="top", ha="left", fontsize=7, transform=ax.transAxes)
            if ax.lines:  # on the loss axis, which is drawn above the IoU axis
                loss_ax.legend(*ax.get_legend_handles_labels(), loc="lower right", fontsize=7, title="labels",
                               title_fontsize=7)
    fig.suptitle("Training curves (validation IoU on the held-out part of the training split; red x: collapsed, "
                 "orange square: unconverged)", fontsize=9)
    save_figure(fig, path, dpi)
    return notes


def label_colours(label: np.ndarray) -> np.ndarray:
    """(H, W) label 1 / 0 / 255 -> (H, W, 3) uint8 KITTI-style colours (magenta, red, black)."""
    out = np.zeros((*label.shape, 3), np.uint8)
    out[label == NAVIGABLE] = NAVIGABLE_COLOUR
    out[(label != NAVIGABLE) & (label != IGNORE)] = NON_NAVIGABLE_COLOUR
    out[label == IGNORE] = IGNORE_COLOUR
    return out


FIGURE_TINT = 0.55  # the figures tint more strongly than psvnet predict's overlays (0.45): small panels


def overlay(rgb: np.ndarray, prob: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """RGB (H, W, 3) uint8 with the predicted navigable region (:func:`psvnet.metrics.navigable`) tinted magenta."""
    return overlay_image(rgb, navigable(prob, threshold), alpha=FIGURE_TINT)


def _panel(image: np.ndarray) -> tuple[np.ndarray, float]:
    """Downsample a panel to at most MAX_PANEL_WIDTH columns; returns it and the scale applied."""
    scale = min(1.0, MAX_PANEL_WIDTH / image.shape[1])
    if scale < 1.0:
        size = (round(image.shape[1] * scale), round(image.shape[0] * scale))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA if image.ndim == 3 else cv2.INTER_NEAREST)
    return image, scale


def _show(ax: Any, image: np.ndarray | None, title: str, polyline: list | None = None, cmap: str | None = None,
          missing: str = "missing") -> None:
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=7)
    if image is None:
        ax.text(0.5, 0.5, missing, ha="center", va="center", fontsize=7, transform=ax.transAxes)
        for spine in ax.spines.values():
            spine.set_linestyle(":")
        return
    shown, scale = _panel(image)
    ax.imshow(shown, cmap=cmap, vmin=0, vmax=1 if cmap else None, interpolation="nearest")
    if polyline:
        poly = (np.asarray(polyline, float) + 0.5) * scale - 0.5
        ax.plot(poly[:, 0], poly[:, 1], color=POLYLINE_COLOUR, linewidth=1.2, marker=".", markersize=2)
        ax.set_xlim(-0.5, shown.shape[1] - 0.5)
        ax.set_ylim(shown.shape[0] - 0.5, -0.5)


def _example(folder: Path, frame: str) -> dict[str, Any] | None:
    meta = folder / f"{frame}.json"
    if not meta.is_file():
        return None
    info = json.loads(meta.read_text())
    info["prob"] = read_png(folder / f"{frame}_prob.png", mode="gray").astype(np.float32) / 255.0
    return info


def _frames(folder: Path) -> list[str]:
    """Frames of an examples folder that have both their probability PNG and their JSON."""
    names = (p.name[: -len("_prob.png")] for p in folder.glob("*_prob.png"))
    return sorted(n for n in names if (folder / f"{n}.json").is_file())


def qualitative_grid(evals: dict[RunKey, dict], dataset: str, methods: tuple[str, ...],
                     fractions: tuple[float, ...], n_frames: int, path: str | Path, dpi: int) -> list[str]:
    """Grid: one column per example frame; rows RGB, GT, then each method (S/O/P) at each fraction
    (a collapsed or unconverged run's panels say so in their title).

    Frames are the first ``n_frames`` (sorted) that every available run saved as an example. Returns
    notes on what was missing.
    """
    rows = [(m, f) for m in methods for f in fractions]
    folders = {r: examples_dir(evals[key_for(r[0], dataset, dataset, r[1])]) for r in rows
               if key_for(r[0], dataset, dataset, r[1]) in evals}
    folders = {r: f for r, f in folders.items() if f is not None}
    name = DATASET_NAMES.get(dataset, dataset)
    if not folders:
        message_figure(path, f"Qualitative results on {name}", [f"no {name} evaluation saved prediction examples "
                                                                "(psvnet evaluate --examples N)"], dpi)
        return [f"qualitative grid {dataset}: no examples"]
    frames = sorted(set.intersection(*(set(_frames(f)) for f in folders.values())))[:n_frames]
    if not frames:
        message_figure(path, f"Qualitative results on {name}", ["the runs saved no common example frame"], dpi)
        return [f"qualitative grid {dataset}: no common example frame"]
    first = next(iter(folders.values()))
    rgb0 = read_png(first / f"{frames[0]}_rgb.png")
    aspect = rgb0.shape[0] / rgb0.shape[1]
    fig = Figure(figsize=(2.6 * len(frames), (2.6 * aspect + 0.25) * (len(rows) + 2)), layout="constrained")
    axes = fig.subplots(len(rows) + 2, len(frames), squeeze=False)
    notes = [f"qualitative grid {dataset}: {METHOD_NAMES.get(m, m)} at {percent_text(percent(f))}% missing"
             for m, f in rows if (m, f) not in folders]
    for c, frame in enumerate(frames):
        rgb = read_png(first / f"{frame}_rgb.png")
        label_path = first / f"{frame}_label.png"
        _show(axes[0, c], rgb, f"RGB {frame}")
        _show(axes[1, c], label_colours(read_png(label_path, mode="gray")) if label_path.is_file() else None, "GT")
        for r, (method, fraction) in enumerate(rows, start=2):
            tag = f"{METHOD_LETTERS.get(method, method)}-{percent_text(percent(fraction))}"
            if method not in PSV_METHODS and fraction == 0.0:
                tag += " (untrained)"
            run = evals.get(key_for(method, dataset, dataset, fraction))
            tag = marked(tag, [] if run is None else list(run_flags(run)))
            ex = _example(folders[(method, fraction)], frame) if (method, fraction) in folders else None
            _show(axes[r, c], None if ex is None else overlay(rgb, ex["prob"]), tag,
                  polyline=None if ex is None else ex.get("polyline"))
    fig.suptitle(f"Qualitative results on {name}: magenta = predicted navigable, yellow = PSV-Net polyline",
                 fontsize=9)
    save_figure(fig, path, dpi)
    return notes


def indoor_examples(metrics: dict[str, Any] | None, n_frames: int, path: str | Path, dpi: int) -> list[str]:
    """INDOOR examples: image, normals, predicted region, polyline; one row per frame."""
    folder = None if metrics is None else examples_dir(metrics)
    if folder is None or not _frames(folder):
        message_figure(path, "INDOOR examples", ["no INDOOR evaluation with saved examples "
                                                 "(psvnet evaluate --dataset indoor --examples N)"], dpi)
        return ["INDOOR examples: none saved"]
    frames = _frames(folder)[:n_frames]
    rgb0 = read_png(folder / f"{frames[0]}_rgb.png")
    aspect = rgb0.shape[0] / rgb0.shape[1]
    fig = Figure(figsize=(4 * 2.4, len(frames) * (2.4 * aspect + 0.3)), layout="constrained")
    axes = fig.subplots(len(frames), 4, squeeze=False)
    for r, frame in enumerate(frames):
        rgb = read_png(folder / f"{frame}_rgb.png")
        ex = _example(folder, frame)
        _show(axes[r, 0], rgb, f"image {frame}")
        _show(axes[r, 1], read_png(folder / f"{frame}_normals.png"), "normals")
        _show(axes[r, 2], None if ex is None else overlay(rgb, ex["prob"]), "predicted region")
        if ex is not None and ex.get("polyline"):
            _show(axes[r, 3], rgb, "polyline", polyline=ex["polyline"])
        else:
            _show(axes[r, 3], None, "polyline", missing="no polyline (method has none)")
    fig.suptitle(f"INDOOR: {METHOD_NAMES.get(metrics['method'], metrics['method'])} trained on "
                 f"{DATASET_NAMES.get(metrics['train_dataset'], metrics['train_dataset'])}", fontsize=9)
    save_figure(fig, path, dpi)
    return []


def dataflow(panels: dict[str, np.ndarray], polyline: np.ndarray | None, title: str, path: str | Path,
             dpi: int) -> None:
    """The data-flow figure: six panels in the paper's order (2 rows x 3 columns).

    Args:
        panels: ``normals`` (H, W, 3) uint8, ``gt`` (H, W, 3) uint8 colours, ``prior``, ``latent``,
            ``pseudo``, ``rendered`` (H, W) float in [0, 1].
        polyline: (T, 2) Net-II vertices drawn over the rendered output.
    """
    order = [("normals", "normal image", None), ("gt", "ground truth", None), ("prior", "prior p(z)", "magma"),
             ("latent", "Net-I latent q(z|x) (navigable channel)", "magma"), ("pseudo", "pseudo label I_q", "gray"),
             ("rendered", "Net-II rendered output R2", "gray")]
    h, w = panels["normals"].shape[:2]
    fig = Figure(figsize=(3 * 3.2, 2 * (3.2 * h / w + 0.35)), layout="constrained")
    axes = fig.subplots(2, 3, squeeze=False).ravel()
    for ax, (key, name, cmap) in zip(axes, order, strict=True):
        _show(ax, panels.get(key), name, cmap=cmap,
              polyline=None if key != "rendered" or polyline is None else np.asarray(polyline).tolist())
    fig.suptitle(title, fontsize=9)
    save_figure(fig, path, dpi)
