"""The typed config of ``psvnet train`` and its resolution from ``params.yaml`` and the CLI.

The budget rule and the frame selection it drives are described in :mod:`psvnet.train`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from psvdata.config import build_config, merge, read_params
from psvdata.errors import ConfigError
from psvnet.methods import METHODS, params_base

Select = Literal["last", "best_val"]


@dataclass(frozen=True)
class TrainConfig:
    """Training run (``params.yaml`` section ``train``; ``train.<method>`` holds the method params).

    Attributes:
        prepared: prepared folder (``psvdata convert``); dataset: its name (recorded, e.g. ``kitti``).
        method: registry name (``psv``, ``sne``, ``off``).
        labels: label fraction in [0, 1] (0, 0.01, 0.3, 1 in the paper).
        out: run directory.
        steps: the budget in optimiser steps (rounded up to whole epochs); or
        epochs: the budget in epochs (exactly one of ``steps`` / ``epochs`` is set).
        batch_size: frames per step (paper: 1).
        input_size: network input (H, W) in pixels.
        seed: weights / shuffle / sampling seed; label_seed: seed of the labelled and validation subsets.
        device: ``cpu``, ``cuda``, ``cuda:0`` ...; num_workers: DataLoader workers.
        prior: Net-I prior .npy (float32 (h, w) from ``psvdata prior``), resized to ``input_size``.
        resume: continue from ``out/last.pt``.
        val_fraction: share of the labelled training frames held out for validation (0 = none).
        val_every: monitor every this many optimiser steps (and after the last epoch).
        select: ``best_val`` (weights of the best validation IoU) or ``last``; see :func:`checkpoint_rule`.
        monitor_frames: training frames with GT used for ``train_iou`` (0 = off).
        bn_frames: training frames used to re-estimate batch-norm statistics before monitoring (0 = off).
        split: split of ``prepared`` to train on, or several comma-separated (``train,benchmark``: the frames
            of each in order); the labelled and validation subsets draw from their labelled frames only.
        params: the method's parameters (validated against its ``Config``).
    """

    prepared: str
    out: str
    method: str = "psv"
    dataset: str = "kitti"
    labels: float = 0.0
    steps: int | None = 200
    epochs: int | None = None
    batch_size: int = 2
    input_size: tuple[int, int] = (96, 320)
    seed: int = 0
    label_seed: int = 0
    device: str = "cpu"
    num_workers: int = 0
    prior: str | None = None
    resume: bool = False
    val_fraction: float = 0.2
    val_every: int = 25
    select: Select = "best_val"
    monitor_frames: int = 8
    bn_frames: int = 16
    split: str = "train"
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"train.method: unknown method {self.method!r}; choose one of {sorted(METHODS)}")
        if not 0.0 <= self.labels <= 1.0:
            raise ConfigError(f"train.labels must be a fraction in [0, 1], got {self.labels}")
        if (self.steps is None) == (self.epochs is None):
            raise ConfigError(f"train: give the budget as exactly one of steps / epochs; got steps = {self.steps}, "
                              f"epochs = {self.epochs}")
        if (self.steps or self.epochs or 0) < 1 or self.batch_size < 1 or min(self.input_size) < 8:
            raise ConfigError(f"train: need a budget >= 1, batch_size >= 1, input_size >= 8 px; got steps "
                              f"{self.steps}, epochs {self.epochs}, {self.batch_size}, {self.input_size}")
        if not 0.0 <= self.val_fraction < 1.0 or self.val_every < 1:
            raise ConfigError(f"train: need 0 <= val_fraction < 1 and val_every >= 1; got {self.val_fraction}, "
                              f"{self.val_every}")


@dataclass(frozen=True)
class TrainResult:
    """What a run wrote: the run directory, model.pt, the history rows and whether it trained."""

    out: Path
    model: Path
    history: list[dict[str, float]]
    trained: bool


def checkpoint_rule(select: str, labels: float, has_validation: bool) -> str:
    """The checkpoint a run keeps (**decision**, one rule for every method): ``select`` for a labelled run with
    validation frames; ``last`` at 0 % labels (choosing among a 0 % run's checkpoints would consume validation
    labels its claim does not have: its validation curve is a monitor only) and without validation frames."""
    return select if labels > 0 and has_validation else "last"


def run_dir(runs: str | Path, dataset: str, method: str, labels: float) -> Path:
    """Default run directory ``<runs>/<dataset>/<method>/labels_<percent>`` (e.g. ``labels_1``)."""
    return Path(runs) / dataset / method / f"labels_{round(100 * labels, 6):g}"


METHOD_SCHEDULE_KEYS = ("steps", "epochs", "batch_size", "select")


def _with_budget(values: dict[str, Any], source: dict[str, Any]) -> dict[str, Any]:
    """Merge ``source`` into ``values``; a source that sets one budget key (steps / epochs) clears the other."""
    source = {k: v for k, v in source.items() if v is not None}
    merged = merge(values, source)
    for key, other in (("steps", "epochs"), ("epochs", "steps")):
        if key in source and other not in source:
            merged[other] = None
    return merged


def load_train_config(params_path: str | Path | None, overrides: dict[str, Any],
                      method_overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Resolve a TrainConfig from ``params.yaml`` and the CLI, later sources winning:

    1. ``train.common`` (the budget and schedule shared by every run),
    2. ``datasets.<dataset>`` (``prepared``, ``prior``, ``input_size`` and ``runs`` of one dataset, plus
       optional per-method sections such as ``psv: {vertices: 50}``),
    3. the schedule keys ``METHOD_SCHEDULE_KEYS`` of the method's section (a published recipe's
       own budget, batch or checkpoint selection),
    4. the CLI ``overrides`` (None values ignored).
    A source that sets ``steps`` clears an earlier ``epochs`` and vice versa. Method params:
    ``train.<method>``, then ``datasets.<dataset>.<method>``, then ``method_overrides`` (``--set
    key=value``); a method with a :func:`~psvnet.methods.params_base` (``psvx`` extends ``psv``) reads its
    base's section before its own at both levels. Without ``--out`` the run goes to :func:`run_dir` under
    ``runs`` (default ``runs``).
    """
    section = read_params(params_path, "train") if params_path is not None else {}
    unknown = sorted(set(section) - {"common", *METHODS})
    if unknown:
        raise ConfigError(f"{params_path}: section train has unknown keys {unknown}; "
                          f"expected 'common' and method sections {sorted(METHODS)}")
    values = _with_budget({}, dict(section.get("common") or {}))
    dataset = overrides.get("dataset") or values.get("dataset", "kitti")
    per_dataset = dict(read_params(params_path, "datasets", dataset)) if params_path is not None else {}
    dataset_methods = {m: per_dataset.pop(m) for m in list(per_dataset) if m in METHODS}
    runs = per_dataset.pop("runs", "runs")
    method = overrides.get("method") or values.get("method", "psv")
    lineage = [m for m in (params_base(method), method) if m is not None]
    params = {**{k: v for m in lineage for k, v in (section.get(m) or {}).items()},
              **{k: v for m in lineage for k, v in (dataset_methods.get(m) or {}).items()}, **(method_overrides or {})}
    schedule = {k: params.pop(k) for k in METHOD_SCHEDULE_KEYS if k in params}
    for source in (per_dataset, schedule, overrides):
        values = _with_budget(values, source)
    values["dataset"] = dataset
    values["method"] = method
    if not values.get("out"):
        values["out"] = str(run_dir(runs, dataset, method, float(values.get("labels", 0.0))))
    values["params"] = params
    return build_config(TrainConfig, values, where="train")
