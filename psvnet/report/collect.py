"""Collect metrics files written by ``psvnet evaluate`` and index them by what they measured.

An evaluation is identified by :class:`RunKey` (method, train dataset, test dataset, label percent,
head), read from the metrics file itself, never from its path, so the runs tree may be laid out in
any way (``dvc.yaml`` names them ``runs/<dataset>/<method>/labels_<pct>/...``). Metrics files written
before the collapse detector and the training record still load: a missing ``collapsed`` counts as not
collapsed and a missing ``training`` as unknown.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from psvdata.errors import DataError
from psvnet.evaluate import SCHEMA, side_paths
from psvnet.methods import default_head

METHOD_NAMES = {"sne": "SNE-RoadSeg", "off": "OFF-Net", "psv": "PSV-Net", "psvx": "PSV-Net, ours"}
METHOD_LETTERS = {"sne": "S", "off": "O", "psv": "P", "psvx": "P*"}
PSV_METHODS = ("psv", "psvx")  # the paper-faithful PSV-Net and "PSV-Net, ours": self-supervised, a 0 % point
FRAME_INDEPENDENT_IOU = 0.95  # pairwise IoU of predictions across test frames at which a row "is the same mask"
DATASET_NAMES = {"kitti": "KITTI", "cityscapes": "Cityscapes", "orfd": "ORFD", "indoor": "INDOOR"}
PRIOR = "prior"  # the tables' reference row: the Net-I prior alone (``psvnet evaluate --head prior``)
ROW_NAMES = {**METHOD_NAMES, PRIOR: "Prior alone"}
# keys every psvnet evaluate metrics file has and the report reads (None allowed where evaluate writes None)
REQUIRED_KEYS = ("method", "train_dataset", "test_dataset", "label_fraction", "head", "fit", "n_images", "per_image",
                 "pooled")
FLAGS = ("collapsed", "unconverged")  # why an evaluation is not evidence (see run_flags)


def percent(fraction: float) -> float:
    """Label fraction (0..1) -> percent, rounded to 6 decimals so that 0.01 -> 1.0 exactly."""
    return round(100.0 * float(fraction), 6)


def percent_text(pct: float) -> str:
    """1.0 -> ``1``, 2.5 -> ``2.5``."""
    return f"{pct:g}"


@dataclass(frozen=True, order=True)
class RunKey:
    """What one metrics file measured."""

    method: str
    train: str
    test: str
    pct: float
    head: str | None = None

    def describe(self) -> str:
        """Human-readable key, e.g. ``PSV-Net trained on KITTI with 1% labels, tested on ORFD (head net1)``."""
        name = METHOD_NAMES.get(self.method, self.method)
        text = f"{name} trained on {DATASET_NAMES.get(self.train, self.train)} with {percent_text(self.pct)}% labels"
        if self.test != self.train:
            text += f", tested on {DATASET_NAMES.get(self.test, self.test)}"
        if self.head is not None and self.head != default_head(self.method):
            text += f" (head {self.head})"
        return text


def key_for(method: str, train: str, test: str, fraction: float, head: str | None = None) -> RunKey:
    """The key of an evaluation; ``head`` None means the method's default head."""
    return RunKey(method, train, test, percent(fraction), head if head is not None else default_head(method))


def read_metrics(path: str | Path) -> dict[str, Any] | None:
    """One metrics file as a dict (with ``_path``), or None when the JSON is not a psvnet metrics file.

    Raises:
        DataError: unparsable JSON, or a file of the metrics schema without one of :data:`REQUIRED_KEYS`
            (decision: an error even inside a searched folder, as it claims to be an evaluation; skipping it
            would list the run as missing).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(path, "a JSON metrics file from `psvnet evaluate`", f"unparsable JSON ({exc})") from exc
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        return None
    missing = [key for key in REQUIRED_KEYS if key not in data]
    if missing:
        raise DataError(path, f"a metrics file of schema {SCHEMA!r} with keys {', '.join(REQUIRED_KEYS)}",
                        f"no {', '.join(missing)}", "rerun `psvnet evaluate` for this run")
    return {**data, "_path": path}


def collect(sources: list[str | Path]) -> tuple[dict[RunKey, dict[str, Any]], list[str]]:
    """Read every metrics file under ``sources`` (folders searched recursively, or files).

    Returns:
        (evaluations by key, warnings). A key met twice keeps the first file in sorted path order and
        adds a warning naming both files.

    Raises:
        DataError: a source path does not exist, a file named explicitly is not a metrics file, or a metrics
            file lacks keys (:func:`read_metrics`).
    """
    found: dict[RunKey, dict[str, Any]] = {}
    warnings: list[str] = []
    for source in sources:
        source = Path(source)
        if source.is_dir():
            files = sorted(source.rglob("*.json"))
        elif source.is_file():
            files = [source]
        else:
            raise DataError(source, "a runs folder or a metrics.json written by `psvnet evaluate`", "no such path")
        for file in files:
            metrics = read_metrics(file)
            if metrics is None:
                if source.is_file():
                    raise DataError(file, f"a metrics file with schema {SCHEMA!r}", "another JSON document")
                continue
            key = key_for(metrics["method"], metrics["train_dataset"], metrics["test_dataset"],
                          metrics["label_fraction"] if metrics["label_fraction"] is not None else float("nan"),
                          metrics["head"])
            if key in found:
                warnings.append(f"{key.describe()}: {file} duplicates {found[key]['_path']} (kept the first)")
                continue
            found[key] = metrics
    return found, warnings


def committed_studies(sources: list[str | Path], datasets: list[str],
                      folder: str = "seeds") -> dict[str, dict[str, Any]]:
    """The committed study of each dataset found as ``<source>/<folder>/<dataset>.json`` under a source folder (the
    first source that has it): ``psvnet seeds`` (``seeds``), ``psvnet tune`` (``tuning``), ``psvnet departures``
    (``departures``), with its tables (the ``.md`` beside it) as ``markdown``; datasets without one are left out."""
    studies: dict[str, dict[str, Any]] = {}
    for dataset in datasets:
        for source in sources:
            path = Path(source) / folder / f"{dataset}.json"
            if path.is_file():
                table = path.with_suffix(".md")
                studies[dataset] = {**json.loads(path.read_text()), "_path": str(path),
                                    "markdown": table.read_text() if table.is_file() else ""}
                break
    return studies


def examples_dir(metrics: dict[str, Any]) -> Path | None:
    """The prediction-examples folder of an evaluation (None when it saved none or it is gone)."""
    rel = metrics.get("examples_dir")
    if not rel:
        return None
    folder = Path(metrics["_path"]).parent / rel
    return folder if folder.is_dir() else None


def prior_key(train: str, test: str) -> RunKey:
    """The prior-alone evaluation: ``psvnet evaluate --head prior`` of the PSV-Net 0% checkpoint (the
    prior does not depend on the label fraction)."""
    return RunKey("psv", train, test, 0.0, PRIOR)


def run_flags(metrics: dict[str, Any]) -> dict[str, str]:
    """``collapsed`` / ``unconverged`` -> reason, for an evaluation that is one or both (else empty).

    Collapsed: the evaluation's ``collapsed`` (:func:`psvnet.metrics.collapse_reason`); unconverged:
    its training record says ``converged`` False. Old metrics files without these keys have no flags.
    """
    flags = {}
    if metrics.get("collapsed"):
        flags["collapsed"] = metrics.get("collapse_reason") or "near-constant predictions"
    training = metrics.get("training") or {}
    if training.get("converged") is False:
        flags["unconverged"] = training.get("convergence") or "validation IoU still rising"
    return flags


def frame_independent(metrics: dict[str, Any] | None) -> str | None:
    """Why an evaluation's predictions do not follow the scene (None when they do, or unmeasured): the mean
    pairwise IoU between its masks of different test frames (:mod:`psvnet.diagnose`) is at least
    :data:`FRAME_INDEPENDENT_IOU` while the GT masks' is below it. Such a row scores a shape, not a
    perception; it is marked in every table but does not by itself void a comparison. The prior and the
    initial polyline (heads ``prior``, ``init``) are the same region for every frame by definition: never flagged."""
    if metrics is None or metrics.get("head") in (PRIOR, "init"):
        return None
    diagnostics = metrics.get("diagnostics") or {}
    pred, gt = diagnostics.get("pairwise_iou_pred"), diagnostics.get("pairwise_iou_gt")
    if pred is None or gt is None or pred < FRAME_INDEPENDENT_IOU or gt >= FRAME_INDEPENDENT_IOU:
        return None
    return f"pairwise IoU {pred:.3f} across test frames (GT {gt:.3f})"


def trained(metrics: dict[str, Any]) -> bool | None:
    """Whether the evaluated run made optimiser steps (False: untrained by design); None when unknown."""
    training = metrics.get("training")
    return None if not training else int(training.get("steps") or 0) > 0


def history(metrics: dict[str, Any]) -> pd.DataFrame | None:
    """The run's per-epoch training curves (``<stem>_history.csv`` beside the metrics file: epoch, step,
    loss, ..., train_iou, val_iou); None when the file is absent or has no rows."""
    path = side_paths(metrics["_path"])["history"]
    if not path.is_file():
        return None
    try:
        frame = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        return None
    return None if frame.empty or "step" not in frame else frame
