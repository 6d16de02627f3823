"""What a training run watches and records (see :mod:`psvnet.train`, "Monitoring").

Batch-norm recalibration before monitoring, the monitored per-image mean IoU, the run summary stored in
every checkpoint (:func:`training_summary`), ``history.csv`` and the dvclive curves.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np
import torch

from psvnet.data import PreparedDataset
from psvnet.methods.base import Method
from psvnet.metrics import confusion_counts, metrics_from_counts, navigable
from psvnet.train_config import TrainConfig, checkpoint_rule

RISING_TOLERANCE = 0.02  # a run whose fitted validation IoU rises more than this over its last half is unconverged


def convergence(val: list[tuple[int, float]]) -> tuple[bool | None, str]:
    """Whether a validation curve ``[(step, iou), ...]`` has stopped rising, and why (None: fewer than 2 points).

    Rule (noise-aware): a least-squares line through the points of the last half of the run (steps >= half the
    last step; at least 3, else the last 3) gives the rise over that half, ``slope x span``, and its standard
    error. The run is unconverged when the rise exceeds :data:`RISING_TOLERANCE` by more than one standard error:
    a curve still climbing steadily is flagged, one that swings around a plateau (batches of two frames swing
    the IoU by +-0.05 between monitored points) is not. With 2 points the rise is their difference.
    """
    if len(val) < 2:
        return None, "no validation frames" if not val else "one validation point"
    half = [(s, v) for s, v in val if s >= 0.5 * val[-1][0]]
    points = half if len(half) >= 3 else val[-3:]
    steps = np.array([s for s, _ in points], dtype=np.float64)
    ious = np.array([v for _, v in points], dtype=np.float64)
    span = float(steps[-1] - steps[0])
    if len(points) == 2 or span <= 0:
        rise, se = float(ious[-1] - ious[0]), 0.0
    else:
        x = steps - steps.mean()
        slope = float((x * (ious - ious.mean())).sum() / (x * x).sum())
        residual = ious - ious.mean() - slope * x
        se = float(np.sqrt((residual ** 2).sum() / (len(points) - 2) / (x * x).sum())) * span
        rise = slope * span
    converged = rise - se <= RISING_TOLERANCE
    why = (f"validation IoU fitted rise {rise:+.3f} (standard error {se:.3f}) over the last {len(points)} "
           f"validation points, steps {int(steps[0])}-{int(steps[-1])}"
           + ("" if converged else f" (> {RISING_TOLERANCE} by more than its standard error: still rising)"))
    return converged, why


def history_csv(rows: list[dict[str, float]]) -> str:
    keys: list[str] = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, restval="")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def stack_frames(dataset: PreparedDataset, indices: list[int]) -> dict[str, torch.Tensor] | None:
    """Frames ``indices`` of ``dataset`` stacked into one batch (None when empty)."""
    if not indices:
        return None
    samples = [dataset[i] for i in indices]
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


def recalibrate_batchnorm(method: Method, batch: dict[str, torch.Tensor] | None, epoch: int) -> bool:
    """Re-estimate every batch-norm layer's running mean and variance from ``batch`` (precise BN).

    The statistics are reset and accumulated as a plain average (momentum None) over one train-mode
    forward pass of the method's loss under a forked RNG, without gradients; the trainable weights
    are untouched. Returns True when the method has batch-norm layers and a batch was given.
    """
    layers = [m for m in method.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if not layers or batch is None:
        return False
    momenta = [m.momentum for m in layers]
    for m in layers:
        m.reset_running_stats()
        m.momentum = None
    was_training = method.training
    method.train()
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        method(batch, epoch)
    for m, momentum in zip(layers, momenta, strict=True):
        m.momentum = momentum
    method.train(was_training)
    return True


def mean_iou(method: Method, batch: dict[str, torch.Tensor] | None) -> float | None:
    """Per-image mean IoU of the method's eval-mode prediction (:func:`psvnet.metrics.navigable`) against
    the batch's labels at the input size; None without frames or without any defined IoU."""
    if batch is None:
        return None
    method.eval()
    with torch.random.fork_rng(devices=[]):
        pred = navigable(method.predict(batch)["prob"]).cpu().numpy()
    label = batch["label"].cpu().numpy().astype(np.uint8)
    counts = np.stack([confusion_counts(pred[i], label[i]) for i in range(pred.shape[0])])
    iou = metrics_from_counts(counts)["iou"]
    return float(np.nanmean(iou)) if np.isfinite(iou).any() else None


def training_summary(config: TrainConfig, history: list[dict[str, Any]], frames: int, labelled: int,
                     val_frames: int, selected: dict[str, Any] | None, initialisation: str) -> dict[str, Any]:
    """The run's summary stored in model.pt and copied into every evaluation (reports' per-run table).

    Keys: ``budget`` (e.g. ``300 steps``), ``steps``, ``epochs``, ``batch_size``, ``frames`` (trained
    on), ``labelled_frames``, ``val_frames``, ``wall_s``, ``final_train_loss``, ``best_val_iou``,
    ``selected_epoch``, ``selected_step``, ``select``, ``initialisation``, ``converged`` (None without a
    validation curve) and ``convergence`` (why). ``selected_*`` name the weights kept: the best
    validation point where :func:`~psvnet.train_config.checkpoint_rule` says ``best_val``, else the last epoch.
    """
    val = [(row["step"], row["val_iou"]) for row in history if isinstance(row.get("val_iou"), float)]
    converged, why = convergence(val)
    last = history[-1] if history else {}
    select = checkpoint_rule(config.select, config.labels, bool(val))
    if select == "last" and history:
        selected = {"epoch": int(last["epoch"]), "step": int(last["step"])}
    return {
        "budget": f"{config.steps} steps" if config.steps is not None else f"{config.epochs} epochs",
        "steps": int(last.get("step", 0)), "epochs": int(last.get("epoch", 0)), "batch_size": config.batch_size,
        "frames": frames, "labelled_frames": labelled, "val_frames": val_frames,
        "wall_s": round(sum(float(r.get("seconds", 0.0)) for r in history), 2),
        "final_train_loss": last.get("loss"),
        "best_val_iou": max((v for _, v in val), default=None),
        "selected_epoch": None if selected is None else selected["epoch"],
        "selected_step": None if selected is None else selected["step"],
        "select": select, "initialisation": initialisation,
        "converged": converged, "convergence": why,
    }


def truncate_curves(folder: Path, after_step: int) -> None:
    """Drop the rows of every dvclive ``*.tsv`` under ``folder`` whose ``step`` is above ``after_step``:
    points an interrupted run logged after its resume state, which the resumed run logs again."""
    from psvdata.io import write_text

    for path in sorted(folder.rglob("*.tsv")):
        lines = path.read_text().splitlines(keepends=True)
        if not lines:
            continue
        header = lines[0].rstrip("\n").split("\t")
        if "step" not in header:
            continue
        col = header.index("step")
        kept = [line for line in lines[1:] if _step_of(line, col) <= after_step]
        if len(kept) != len(lines) - 1:
            write_text(path, "".join([lines[0], *kept]))


def _step_of(line: str, col: int) -> float:
    try:
        return float(line.rstrip("\n").split("\t")[col])
    except (IndexError, ValueError):
        return float("inf")


class LiveCurves:
    """dvclive logger of the per-epoch curves (rank 0 only), or nothing when ``out`` is None. A resumed run
    (``after_epoch`` epochs done) first drops the points logged after that epoch, so none appears twice."""

    def __init__(self, out: Path | None, resume: bool, after_epoch: int = 0) -> None:
        self.live = None
        if out is not None:
            from dvclive import Live  # imported lazily: it pulls in dvc

            if resume and (out / "live").is_dir():
                truncate_curves(out / "live", after_epoch)
            self.live = Live(dir=str(out / "live"), resume=resume, save_dvc_exp=False, dvcyaml=False)

    def log(self, row: dict[str, Any]) -> None:
        if self.live is None:
            return
        self.live.step = int(row["epoch"])
        for key in ("loss", "train_iou", "val_iou"):
            if isinstance(row.get(key), float):
                self.live.log_metric(f"train/{key}" if key == "loss" else key, row[key])
        self.live.log_metric("step", int(row["step"]))
        self.live.next_step()

    def end(self) -> None:
        if self.live is not None:
            self.live.end()
