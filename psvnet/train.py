"""``psvnet train``: the one training loop for every registered method (PSV-Net and the baselines).

Only the :class:`~psvnet.methods.base.Method` interface is used: ``trains_on`` decides the frames
(``all`` / ``labelled`` / ``none``), ``forward`` gives the losses, ``make_optimizers`` /
``make_schedulers`` / ``on_epoch_start`` the schedule, ``predict`` the monitored IoUs.

The budget rule (**decision**, one rule for every method): a run makes ``steps`` optimiser steps of
``batch_size`` frames, whatever the size of the set it trains on, rounded up to whole epochs (epochs =
ceil(steps / batches per epoch)); so a 1 % run (one frame) gets as many updates as a 100 % run, not
one per epoch. A profile may instead give ``epochs`` (the paper profile: the published recipes count
epochs); a method section may override the budget only where its published recipe says so.

Frames: a seeded validation part of the labelled training frames (``val_fraction``, at least one
frame when two or more are labelled) is held out from training for every method and label fraction;
the labelled subsets (:func:`psvnet.data.labelled_subset`) are drawn from the remaining labelled
frames, and methods training on ``all`` frames (PSV-Net) use every remaining frame, labelled or not.

Monitoring (every ``val_every`` steps, at the end of the epoch that reaches it, and after the last
epoch): batch-norm running statistics are re-estimated on up to ``bn_frames`` training frames
(:func:`recalibrate_batchnorm`: with few updates the running averages are mostly their initial
values, so eval mode would not show what the network learnt), then ``train_iou`` (up to
``monitor_frames`` training frames with GT, a monitor only: PSV-Net never sees those labels at 0 %)
and ``val_iou`` (the validation frames) are the per-image mean IoU in eval mode at the input size.
``select: best_val`` keeps the weights of the best validation IoU (the baselines' published recipes);
``last`` keeps the final ones.

Run directory contract::

    RUNDIR/model.pt      final (selected) checkpoint, psvnet.checkpoint.load_method; its ``training``
                         dict is the run's summary (see :func:`training_summary`)
    RUNDIR/last.pt       resume state, written after an epoch when ``RESUME_EVERY_S`` have passed since
                         the last write, and after the last epoch (a 1 % run has one step per epoch:
                         rewriting a 300 MB state 200 times cost more than its training)
    RUNDIR/history.csv   one row per epoch: epoch, step (cumulative), mean of every loss term over the
                         epoch's steps, lr<k> of each optimiser, seconds, train_iou, val_iou (empty
                         where not monitored)
    RUNDIR/live/         the same curves through dvclive (``metrics.json``, ``plots/metrics/*.tsv``):
                         ``dvc plots show``/``diff`` and ``dvc exp show`` read them
    RUNDIR/config.json   resolved config, method params, frames, git revision, ``trained``, warnings

Reproducibility: the method is built right after seeding; the shuffle of epoch ``e`` is seeded with
``seed + e``; monitoring runs under a forked RNG, so it never changes the training trajectory;
torch's RNG state is saved in ``last.pt`` and restored by ``--resume``.

Distributed: launched by ``torchrun`` (env ``WORLD_SIZE`` > 1) it joins a process group (gloo on
CPU, nccl on CUDA), shards frames with a DistributedSampler and wraps the method in
DistributedDataParallel (``find_unused_parameters=True``), rebuilt whenever the set of trainable
parameters changes (PSV-Net's Net-I freeze). Only rank 0 monitors and writes.
"""

from __future__ import annotations

import copy
import csv
import io
import math
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Subset
from torch.utils.data.distributed import DistributedSampler
from tqdm import tqdm

from psvdata.config import build_config, merge, read_params, to_dict
from psvdata.errors import ConfigError, DataError
from psvdata.io import write_json, write_text
from psvdata.layout import INDEX_FILE
from psvdata.prior import load_prior
from psvnet.checkpoint import git_revision, load_checkpoint, save_checkpoint
from psvnet.data import PreparedDataset, labelled_subset, validation_subset
from psvnet.methods import METHODS, build_method
from psvnet.methods.base import Method
from psvnet.metrics import confusion_counts, metrics_from_counts, navigable

Select = Literal["last", "best_val"]
RISING_TOLERANCE = 0.02  # a run whose validation IoU rose more than this over its last quarter is unconverged
RESUME_EVERY_S = 60.0  # last.pt is rewritten at most this often (and after the last epoch)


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
        select: ``best_val`` (weights of the best validation IoU) or ``last``.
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
    select: Select = "last"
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


def run_dir(runs: str | Path, dataset: str, method: str, labels: float) -> Path:
    """Default run directory ``<runs>/<dataset>/<method>/labels_<percent>`` (e.g. ``labels_1``)."""
    return Path(runs) / dataset / method / f"labels_{round(100 * labels, 6):g}"


METHOD_SCHEDULE_KEYS = ("steps", "epochs", "batch_size", "select")
RESUME_KEYS = ("prepared", "dataset", "split", "seed", "label_seed", "batch_size", "val_fraction", "select")
"""Settings a resumed run must share with its ``last.pt`` (the budget may grow: a resume may train on)."""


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
    key=value``). Without ``--out`` the run goes to :func:`run_dir` under ``runs`` (default ``runs``).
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
    params = {**(section.get(method) or {}), **(dataset_methods.get(method) or {}), **(method_overrides or {})}
    schedule = {k: params.pop(k) for k in METHOD_SCHEDULE_KEYS if k in params}
    for source in (per_dataset, schedule, overrides):
        values = _with_budget(values, source)
    values["dataset"] = dataset
    values["method"] = method
    if not values.get("out"):
        values["out"] = str(run_dir(runs, dataset, method, float(values.get("labels", 0.0))))
    values["params"] = params
    return build_config(TrainConfig, values, where="train")


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)


def _dist_info() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


def _history_csv(rows: list[dict[str, float]]) -> str:
    keys: list[str] = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=keys, restval="")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _trainable(method: Method) -> tuple[str, ...]:
    return tuple(n for n, p in method.named_parameters() if p.requires_grad)


def _stack(dataset: PreparedDataset, indices: list[int]) -> dict[str, torch.Tensor] | None:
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
    validation point with ``select: best_val``, else the last epoch.
    """
    val = [(row["step"], row["val_iou"]) for row in history if isinstance(row.get("val_iou"), float)]
    converged, why = None, "no validation frames"
    if len(val) >= 2:
        quarter = [v for s, v in val if s <= 0.75 * val[-1][0]] or [val[0][1]]
        rise = val[-1][1] - quarter[-1]
        converged = rise <= RISING_TOLERANCE
        why = (f"validation IoU rose {rise:+.3f} over the last quarter of the run"
               + ("" if converged else f" (> {RISING_TOLERANCE}: still rising)"))
    last = history[-1] if history else {}
    select = config.select if val else "last"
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


class _Live:
    """dvclive logger of the per-epoch curves (rank 0 only), or nothing when ``out`` is None."""

    def __init__(self, out: Path | None, resume: bool) -> None:
        self.live = None
        if out is not None:
            from dvclive import Live  # imported lazily: it pulls in dvc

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


def train(config: TrainConfig) -> TrainResult:
    """Train ``config.method`` on the prepared folder and write the run directory (see module doc)."""
    rank, world, local_rank = _dist_info()
    distributed = world > 1
    device = torch.device(config.device)
    if distributed and not dist.is_initialized():
        if device.type == "cuda":
            device = torch.device("cuda", local_rank)
            torch.cuda.set_device(device)
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    try:
        return _Run(config, device, rank, world).run()
    finally:
        if distributed and dist.is_initialized():
            dist.destroy_process_group()


class _Run:
    """One training run: frames, method, optimisers, the epoch loop, monitoring and checkpoints."""

    def __init__(self, config: TrainConfig, device: torch.device, rank: int, world: int) -> None:
        self.config, self.device, self.rank, self.world = config, device, rank, world
        self.writer = rank == 0
        self.out = Path(config.out)
        self.size = tuple(config.input_size)
        prepared = Path(config.prepared)
        self.dataset = PreparedDataset(prepared, config.split, self.size, cache=True)
        n_frames = len(self.dataset)
        if n_frames == 0:
            raise DataError(prepared / INDEX_FILE, f"frames in split {config.split!r}", "none")
        has_label = [f.has_label for f in self.dataset.frames]
        self.val = [int(i) for i in validation_subset(has_label, config.val_fraction, config.label_seed)]
        pool = [i for i in range(n_frames) if i not in set(self.val)]
        pool_labelled = [i for i in pool if has_label[i]]
        if config.labels > 0 and not pool_labelled:
            raise DataError(prepared / INDEX_FILE, f"labelled {config.split!r} frames for --labels {config.labels}",
                            "no labelled frame outside the validation part",
                            "train with --labels 0, or convert a dataset split that has ground truth")
        picks = labelled_subset(len(pool_labelled), config.labels, config.label_seed)
        self.labelled = [pool_labelled[int(i)] for i in picks]
        self.dataset.labelled = set(self.labelled)
        self.prior = load_prior(config.prior, self.size) if config.prior is not None else None

        _seed_everything(config.seed)
        self.method = build_method(config.method, config.params, self.size, self.prior).to(device)
        self.mode = self.method.trains_on(config.labels)
        if self.mode not in ("all", "labelled", "none"):
            raise ValueError(f"{config.method}.trains_on returned {self.mode!r}; expected 'all', 'labelled' or 'none'")
        self.frames = pool if self.mode == "all" else self.labelled if self.mode == "labelled" else []
        if not self.frames:
            self.mode = "none"
        per_rank = math.ceil(len(self.frames) / world) if self.frames else 0
        self.steps_per_epoch = math.ceil(per_rank / config.batch_size) if per_rank else 0
        self.epochs = (config.epochs if config.epochs is not None
                       else math.ceil(config.steps / self.steps_per_epoch) if self.steps_per_epoch else 0)
        self.optimizers = self.method.make_optimizers()
        self.schedulers = self.method.make_schedulers(self.optimizers)
        self.warnings = self.method.schedule_warnings(self.epochs, self.steps_per_epoch) if self.epochs else []
        if config.select == "best_val" and not self.val:
            self.warnings.append("select best_val without validation frames: the last weights are kept")
        full = PreparedDataset(prepared, config.split, self.size)  # labels visible: monitors only
        self.monitor = _stack(full, [i for i in self.frames if has_label[i]][: config.monitor_frames])
        self.val_batch = _stack(full, self.val)
        self.bn_batch = _stack(self.dataset, self.frames[: config.bn_frames]) if config.bn_frames else None
        self.history: list[dict[str, Any]] = []
        self.selected: dict[str, Any] | None = None
        self.resolved = {
            **to_dict(config), "method_params": to_dict(self.method.config), "git_rev": git_revision(),
            "trains_on": self.mode, "trained": self.mode != "none", "n_frames": n_frames,
            "epochs_resolved": self.epochs, "steps_per_epoch": self.steps_per_epoch,
            "labelled_frames": [self.dataset.frames[i].frame for i in self.labelled],
            "val_frames": [self.dataset.frames[i].frame for i in self.val],
            "initialisation": self.method.initialisation, "world_size": world, "warnings": self.warnings,
            "note": "" if self.mode != "none" else
            f"{config.method} has nothing to train at label fraction {config.labels}: model.pt holds the seeded "
            "initial (untrained) weights, epoch 0",
        }

    def payload(self, epoch: int, resumable: bool = False) -> dict[str, Any]:
        """Checkpoint dict; only ``last.pt`` (resumable) carries the optimiser, scheduler and RNG state
        and the selected weights so far, which ``model.pt`` does not need."""
        ckpt = {
            "method": self.config.method, "method_params": to_dict(self.method.config),
            "input_size": list(self.size), "prior": self.prior, "train_config": self.resolved,
            "dataset": self.config.dataset, "label_fraction": self.config.labels, "epoch": epoch,
            "state_dict": self.method.state_dict(), "history": self.history,
            "training": training_summary(self.config, self.history, len(self.frames), len(self.labelled),
                                         len(self.val), self.selected, self.method.initialisation),
        }
        if resumable:
            ckpt.update({"optimizers": [o.state_dict() for o in self.optimizers],
                         "schedulers": [s.state_dict() for s in self.schedulers], "rng": torch.get_rng_state(),
                         "selected": self.selected})
        return ckpt

    def run(self) -> TrainResult:
        config, out = self.config, self.out
        for line in self.warnings:
            print(f"warning: {line}")
        if self.writer:
            out.mkdir(parents=True, exist_ok=True)
            write_json(out / "config.json", self.resolved)
        if self.mode == "none":
            if self.writer:
                save_checkpoint(out / "model.pt", self.payload(0))
                write_text(out / "history.csv", "epoch\n")
            print(f"{config.method}: nothing to train at labels={config.labels}; untrained model -> {out / 'model.pt'}")
            return TrainResult(out, out / "model.pt", [], False)
        start = 0
        if config.resume and (out / "last.pt").is_file():
            start = self._resume(out / "last.pt")
        live = _Live(out if self.writer else None, resume=start > 0)
        ddp: torch.nn.Module | None = None
        trainable: tuple[str, ...] = ()
        saved = time.monotonic()
        for epoch in range(start, self.epochs):
            self.method.train()
            self.method.on_epoch_start(epoch, self.epochs)
            if self.world > 1 and _trainable(self.method) != trainable:
                trainable = _trainable(self.method)
                ddp = torch.nn.parallel.DistributedDataParallel(
                    self.method, device_ids=[self.device.index] if self.device.type == "cuda" else None,
                    find_unused_parameters=True)
            row = self.epoch(ddp if ddp is not None else self.method, epoch)
            if self.writer:
                live.log(row)
                if epoch + 1 == self.epochs or time.monotonic() - saved >= RESUME_EVERY_S:
                    save_checkpoint(out / "last.pt", self.payload(epoch + 1, resumable=True))
                    saved = time.monotonic()
                write_text(out / "history.csv", _history_csv(self.history))
                print(f"{config.method} epoch {epoch + 1}/{self.epochs} (step {row['step']}): loss "
                      f"{row.get('loss', float('nan')):.4f}, train IoU {row.get('train_iou', '')}, val IoU "
                      f"{row.get('val_iou', '')}, {row['seconds']:.1f} s")
        live.end()
        if self.writer:
            if self.selected is not None and config.select == "best_val":  # selected only with validation frames
                self.method.load_state_dict(self.selected["state_dict"])
            final = self.payload(self.epochs)
            save_checkpoint(out / "model.pt", final)
            summary = final["training"]
            print(f"{config.method}: trained {summary['steps']} steps / {self.epochs} epochs on {len(self.frames)} "
                  f"frames ({len(self.labelled)} labelled); kept epoch {summary['selected_epoch']} "
                  f"({summary['select']}; best val IoU {summary['best_val_iou']}) -> {out / 'model.pt'}")
        if self.world > 1:
            dist.barrier()
        return TrainResult(out, out / "model.pt", self.history, True)

    def epoch(self, model: torch.nn.Module, epoch: int) -> dict[str, Any]:
        """One epoch of optimiser steps, then the schedulers and, when due, monitoring; returns its row."""
        config = self.config
        train_set = Subset(self.dataset, self.frames)
        if self.world > 1:
            sampler = DistributedSampler(train_set, num_replicas=self.world, rank=self.rank, shuffle=True,
                                         seed=config.seed)
            sampler.set_epoch(epoch)
            loader = DataLoader(train_set, batch_size=config.batch_size, sampler=sampler,
                                num_workers=config.num_workers)
        else:
            generator = torch.Generator().manual_seed(config.seed + epoch)
            loader = DataLoader(train_set, batch_size=config.batch_size, shuffle=True, generator=generator,
                                num_workers=config.num_workers)
        t0 = time.perf_counter()
        sums: dict[str, float] = {}
        steps = 0
        bar = tqdm(loader, desc=f"{config.method} epoch {epoch + 1}/{self.epochs}", unit="batch",
                   disable=not self.writer, leave=False)
        for step, batch in enumerate(bar):
            batch = {k: v.to(self.device) for k, v in batch.items()}
            losses = model(batch, epoch)
            self._check_finite(losses["loss"], batch, epoch, step)
            for o in self.optimizers:
                o.zero_grad(set_to_none=True)
            losses["loss"].backward()
            for o in self.optimizers:
                o.step()
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            steps += 1
            bar.set_postfix(loss=f"{float(losses['loss'].detach()):.4f}")
        for s in self.schedulers:
            s.step()
        counts = {k: steps for k in sums}
        if self.world > 1:  # loss keys may differ between ranks (e.g. a CE term only with labelled frames)
            gathered: list[Any] = [None] * self.world
            dist.all_gather_object(gathered, (sums, steps))
            sums, counts = {}, {}
            for part, n in gathered:
                for k, v in part.items():
                    sums[k], counts[k] = sums.get(k, 0.0) + v, counts.get(k, 0) + n
        done = (epoch + 1) * self.steps_per_epoch
        row: dict[str, Any] = {"epoch": epoch + 1, "step": done,
                               **{k: sums[k] / max(1, counts[k]) for k in sorted(sums)}}
        for k, o in enumerate(self.optimizers):
            row[f"lr{k}"] = o.param_groups[0]["lr"]
        due = done // config.val_every > (done - self.steps_per_epoch) // config.val_every
        if self.writer and (due or epoch + 1 == self.epochs):
            self._monitor(row, epoch)
        row["seconds"] = round(time.perf_counter() - t0, 3)
        self.history.append(row)
        return row

    def _monitor(self, row: dict[str, Any], epoch: int) -> None:
        """Re-estimate batch-norm statistics, then log train / validation IoU and keep the best weights."""
        recalibrate_batchnorm(self.method, self.bn_batch, epoch)
        for key, batch in (("train_iou", self.monitor), ("val_iou", self.val_batch)):
            value = mean_iou(self.method, batch)
            if value is not None:
                row[key] = value
        self.method.train()
        val = row.get("val_iou")
        if val is not None and (self.selected is None or val > self.selected["val_iou"]):
            self.selected = {"epoch": row["epoch"], "step": row["step"], "val_iou": val,
                             "state_dict": copy.deepcopy(self.method.state_dict())}

    def _check_finite(self, loss: torch.Tensor, batch: dict[str, torch.Tensor], epoch: int, step: int) -> None:
        bad = torch.tensor(float(not torch.isfinite(loss).all()), device=self.device)
        if self.world > 1:
            dist.all_reduce(bad)
        if bad.item() > 0:
            names = [self.dataset.frames[int(i)].frame for i in batch["index"].tolist()]
            raise FloatingPointError(
                f"{self.config.method}: non-finite loss {loss.item()} at epoch {epoch + 1}, step {step + 1} "
                f"(rank {self.rank}), frames {names} of {self.config.prepared} split {self.config.split!r}; "
                "check those frames' normals/labels or lower the learning rate")

    def _resume(self, path: Path) -> int:
        """Restore weights, optimisers, schedulers, RNG and the selection from ``last.pt``; refuse another run."""
        ckpt = load_checkpoint(path)
        config = self.config
        mine = {"method": config.method, "method_params": to_dict(self.method.config),
                "input_size": list(config.input_size), "label_fraction": config.labels}
        stored_config = ckpt.get("train_config") or {}
        changed = [f"{k}: {ckpt.get(k)!r} -> {v!r}" for k, v in mine.items() if ckpt.get(k) != v]
        changed += [f"{k}: {stored_config.get(k)!r} -> {getattr(config, k)!r}" for k in RESUME_KEYS
                    if stored_config.get(k) != getattr(config, k)]
        if changed:
            raise DataError(path, "a resume state of the same run", "a run with other settings: " + "; ".join(changed),
                            "use another --out, or drop --resume to start afresh")
        if "optimizers" not in ckpt:
            raise DataError(path, "a resume state (last.pt, with optimiser state)", "a final model without one")
        self.method.load_state_dict(ckpt["state_dict"])
        for o, state in zip(self.optimizers, ckpt["optimizers"], strict=True):
            o.load_state_dict(state)
        for s, state in zip(self.schedulers, ckpt["schedulers"], strict=True):
            s.load_state_dict(state)
        torch.set_rng_state(ckpt["rng"])
        self.history = list(ckpt.get("history", []))
        self.selected = ckpt.get("selected")
        print(f"resuming {config.method} from {path} after epoch {ckpt['epoch']}")
        return int(ckpt["epoch"])
