"""``psvnet train``: the one training loop for every registered method (PSV-Net and the baselines).

Only the :class:`~psvnet.methods.base.Method` interface is used: ``trains_on`` decides the frames
(``all`` / ``labelled`` / ``none``), ``forward`` gives the losses, ``make_optimizers`` /
``make_schedulers`` / ``on_epoch_start`` the schedule, ``predict`` the quick train-subset IoU.

Run directory contract::

    RUNDIR/model.pt      final checkpoint (psvnet.checkpoint.load_method)
    RUNDIR/last.pt       resume state, written after every epoch
    RUNDIR/history.csv   one row per epoch: epoch, mean of every loss term over the epoch's steps (a
                         term a step does not return counts as 0), lr<k> of each optimiser,
                         seconds, train_iou (mean IoU of up to ``monitor_frames`` train frames with
                         GT; a monitor only, computed on frames whose labels may be hidden from training)
    RUNDIR/config.json   resolved config, method params, labelled frames, git revision, ``trained``

Reproducibility: the method is built right after seeding; the shuffle of epoch ``e`` is seeded with
``seed + e``; torch's RNG state (Gumbel noise) is saved in ``last.pt`` and restored by ``--resume``,
so on CPU a resumed run ends with the same weights as an uninterrupted one.

Distributed: launched by ``torchrun`` (env ``WORLD_SIZE`` > 1) it joins a process group (gloo on
CPU, nccl on CUDA), shards frames with a DistributedSampler and wraps the method in
DistributedDataParallel (``find_unused_parameters=True``), rebuilt whenever the set of trainable
parameters changes (PSV-Net's Net-I freeze). Only rank 0 writes.
"""

from __future__ import annotations

import csv
import io
import math
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Subset
from torch.utils.data.distributed import DistributedSampler
from tqdm import tqdm

from psvdata.config import build_config, merge, read_params, to_dict
from psvdata.errors import ConfigError, DataError
from psvdata.io import write_json, write_text
from psvdata.labels import IGNORE
from psvdata.layout import INDEX_FILE
from psvnet.checkpoint import git_revision, load_checkpoint, save_checkpoint
from psvnet.data import PreparedDataset, labelled_subset
from psvnet.methods import METHODS, build_method
from psvnet.methods.base import Method


@dataclass(frozen=True)
class TrainConfig:
    """Training run (``params.yaml`` section ``train``; ``train.<method>`` holds the method params).

    Attributes:
        prepared: prepared folder (``psvdata convert``); dataset: its name (recorded, e.g. ``kitti``).
        method: registry name (``psv``, ``sne``, ``off``).
        labels: label fraction in [0, 1] (0, 0.01, 0.3, 1 in the paper).
        out: run directory.
        epochs, batch_size: schedule (paper: 15, 1).
        input_size: network input (H, W) in pixels.
        seed: weights / shuffle / sampling seed; label_seed: seed of the labelled subset.
        device: ``cpu``, ``cuda``, ``cuda:0`` ...; num_workers: DataLoader workers.
        prior: Net-I prior .npy (float32 (h, w) from ``psvdata prior``), resized to ``input_size``.
        resume: continue from ``out/last.pt``.
        monitor_frames: train frames used for the per-epoch IoU (0 = off).
        split: split of ``prepared`` to train on.
        params: the method's parameters (validated against its ``Config``).
    """

    prepared: str
    out: str
    method: str = "psv"
    dataset: str = "kitti"
    labels: float = 0.0
    epochs: int = 6
    batch_size: int = 2
    input_size: tuple[int, int] = (96, 320)
    seed: int = 0
    label_seed: int = 0
    device: str = "cpu"
    num_workers: int = 0
    prior: str | None = None
    resume: bool = False
    monitor_frames: int = 8
    split: str = "train"
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"train.method: unknown method {self.method!r}; choose one of {sorted(METHODS)}")
        if not 0.0 <= self.labels <= 1.0:
            raise ConfigError(f"train.labels must be a fraction in [0, 1], got {self.labels}")
        if self.epochs < 1 or self.batch_size < 1 or min(self.input_size) < 8:
            raise ConfigError(f"train: need epochs >= 1, batch_size >= 1, input_size >= 8 px; got {self.epochs}, "
                              f"{self.batch_size}, {self.input_size}")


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


METHOD_SCHEDULE_KEYS = ("epochs", "batch_size")


def load_train_config(params_path: str | Path | None, overrides: dict[str, Any],
                      method_overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Resolve a TrainConfig from ``params.yaml`` and the CLI, later sources winning:

    1. ``train.common`` (schedule shared by every run),
    2. ``datasets.<dataset>`` (``prepared``, ``prior``, ``input_size`` and ``runs`` of one dataset, plus
       optional per-method sections such as ``psv: {vertices: 50}``),
    3. the CLI ``overrides`` (None values ignored).
    Method params: ``train.<method>``, then ``datasets.<dataset>.<method>``, then ``method_overrides``
    (``--set key=value``). A method section may also set the schedule keys ``METHOD_SCHEDULE_KEYS``
    (e.g. ``train.psv.epochs``: PSV-Net's Net-I needs more steps than a baseline); they override
    ``train.common`` and the dataset, and the CLI overrides them. Without ``--out`` the run goes to
    :func:`run_dir` under ``runs`` (default ``runs``), so ``psvnet train --dataset kitti --method psv
    --labels 0.01`` needs no other flag.
    """
    section = read_params(params_path, "train") if params_path is not None else {}
    unknown = sorted(set(section) - {"common", *METHODS})
    if unknown:
        raise ConfigError(f"{params_path}: section train has unknown keys {unknown}; "
                          f"expected 'common' and method sections {sorted(METHODS)}")
    values = dict(section.get("common") or {})
    dataset = overrides.get("dataset") or values.get("dataset", "kitti")
    per_dataset = dict(read_params(params_path, "datasets", dataset)) if params_path is not None else {}
    dataset_methods = {m: per_dataset.pop(m) for m in list(per_dataset) if m in METHODS}
    runs = per_dataset.pop("runs", "runs")
    method = overrides.get("method") or values.get("method", "psv")
    params = {**(section.get(method) or {}), **(dataset_methods.get(method) or {}), **(method_overrides or {})}
    schedule = {k: params.pop(k) for k in METHOD_SCHEDULE_KEYS if k in params}
    values = merge(merge(merge(values, per_dataset), schedule), overrides)
    values["dataset"] = dataset
    values["method"] = method
    if not values.get("out"):
        values["out"] = str(run_dir(runs, dataset, method, float(values.get("labels", 0.0))))
    values["params"] = params
    return build_config(TrainConfig, values, where="train")


def load_prior(path: str | Path, size: tuple[int, int]) -> np.ndarray:
    """Read a prior .npy (float32 (h, w), values in (0, 1)) and resize it bilinearly to ``size`` (H, W).

    Raises:
        DataError: not 2-D, non-finite, outside [0, 1], or of an aspect ratio that differs from
            ``size`` by more than 10% (a prior made for another dataset or crop).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "a prior .npy written by `psvdata prior`", "no such file")
    try:
        prior = np.load(path)
    except (ValueError, OSError) as exc:
        raise DataError(path, "a prior .npy written by `psvdata prior`", f"an unreadable file ({exc})") from exc
    if prior.ndim != 2 or min(prior.shape) < 2:
        raise DataError(path, "a 2-D (H, W) prior", f"an array of shape {prior.shape}")
    if not np.issubdtype(prior.dtype, np.floating) or not np.isfinite(prior).all():
        raise DataError(path, "finite float probabilities", f"dtype {prior.dtype} with non-finite values")
    if prior.min() < 0 or prior.max() > 1:
        raise DataError(path, "probabilities in [0, 1]", f"values in [{prior.min():.3g}, {prior.max():.3g}]")
    aspect, want = prior.shape[1] / prior.shape[0], size[1] / size[0]
    if abs(aspect / want - 1) > 0.1:
        raise DataError(path, f"a prior of the input's aspect ratio ({size[0]}x{size[1]}, W/H = {want:.2f})",
                        f"shape {prior.shape} (W/H = {aspect:.2f})",
                        "build the prior from the same dataset (psvdata prior) or pass the matching --input-size")
    return cv2.resize(prior.astype(np.float32), (size[1], size[0]), interpolation=cv2.INTER_LINEAR)


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)


def _dist_info() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


def _iou(pred: torch.Tensor, label: torch.Tensor) -> float:
    valid = label != IGNORE
    inter = ((pred & (label == 1)) & valid).sum().item()
    union = ((pred | (label == 1)) & valid).sum().item()
    return inter / union if union else float("nan")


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
        return _train(config, device, rank, world)
    finally:
        if distributed and dist.is_initialized():
            dist.destroy_process_group()


def _train(config: TrainConfig, device: torch.device, rank: int, world: int) -> TrainResult:
    out = Path(config.out)
    writer = rank == 0
    size = tuple(config.input_size)
    prepared = Path(config.prepared)
    dataset = PreparedDataset(prepared, config.split, size, cache=True)
    n_frames = len(dataset)
    if n_frames == 0:
        raise DataError(prepared / INDEX_FILE, f"frames in split {config.split!r}", "none")
    n_with_gt = sum(f.has_label for f in dataset.frames)
    if config.labels > 0 and n_with_gt < n_frames:
        raise DataError(prepared / INDEX_FILE, f"labels for every {config.split!r} frame (--labels {config.labels})",
                        f"{n_with_gt} of {n_frames} frames labelled",
                        "train with --labels 0, or convert a dataset split that has ground truth")
    labelled = labelled_subset(n_frames, config.labels, config.label_seed)
    dataset.labelled = set(int(i) for i in labelled)
    prior = load_prior(config.prior, size) if config.prior is not None else None

    _seed_everything(config.seed)
    method = build_method(config.method, config.params, size, prior).to(device)
    mode = method.trains_on(config.labels)
    if mode not in ("all", "labelled", "none"):
        raise ValueError(f"{config.method}.trains_on returned {mode!r}; expected 'all', 'labelled' or 'none'")
    frames = list(range(n_frames)) if mode == "all" else [int(i) for i in labelled] if mode == "labelled" else []
    if mode == "labelled" and not frames:
        mode = "none"
    optimizers = method.make_optimizers()
    schedulers = method.make_schedulers(optimizers)
    resolved = {
        **to_dict(config), "method_params": to_dict(method.config), "git_rev": git_revision(),
        "trains_on": mode, "trained": mode != "none", "n_frames": n_frames,
        "labelled_frames": [dataset.frames[i].frame for i in labelled], "world_size": world,
        "note": "" if mode != "none" else
        f"{config.method} has nothing to train at label fraction {config.labels}: model.pt holds the seeded "
        "initial (untrained) weights, epoch 0",
    }

    def payload(epoch: int, history: list[dict[str, float]], resumable: bool = False) -> dict[str, Any]:
        """Checkpoint dict; only ``last.pt`` (resumable) carries the optimiser, scheduler and RNG state,
        which ``model.pt`` does not need (Adam's moments would triple its size)."""
        ckpt = {
            "method": config.method, "method_params": to_dict(method.config), "input_size": list(size),
            "prior": prior, "train_config": resolved, "dataset": config.dataset, "label_fraction": config.labels,
            "epoch": epoch, "state_dict": method.state_dict(), "history": history,
        }
        if resumable:
            ckpt.update({"optimizers": [o.state_dict() for o in optimizers],
                         "schedulers": [s.state_dict() for s in schedulers], "rng": torch.get_rng_state()})
        return ckpt

    if writer:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "config.json", resolved)
    if mode == "none":
        if writer:
            save_checkpoint(out / "model.pt", payload(0, []))
            write_text(out / "history.csv", "epoch\n")
        print(f"{config.method}: nothing to train at labels={config.labels}; untrained model -> {out / 'model.pt'}")
        return TrainResult(out, out / "model.pt", [], False)

    start, history = 0, []
    if config.resume and (out / "last.pt").is_file():
        start, history = _resume(out / "last.pt", config, method, optimizers, schedulers)
    train_set = Subset(dataset, frames)
    monitor = _monitor_batch(prepared, config, size, n_frames) if writer else None
    ddp: torch.nn.Module | None = None
    trainable: tuple[str, ...] = ()
    for epoch in range(start, config.epochs):
        method.train()
        method.on_epoch_start(epoch)
        if world > 1 and _trainable(method) != trainable:
            trainable = _trainable(method)
            ddp = torch.nn.parallel.DistributedDataParallel(
                method, device_ids=[device.index] if device.type == "cuda" else None, find_unused_parameters=True)
        model = ddp if ddp is not None else method
        if world > 1:
            sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=config.seed)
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
        bar = tqdm(loader, desc=f"{config.method} epoch {epoch + 1}/{config.epochs}", unit="batch",
                   disable=not writer, leave=False)
        for step, batch in enumerate(bar):
            batch = {k: v.to(device) for k, v in batch.items()}
            losses = model(batch, epoch)
            loss = losses["loss"]
            bad = torch.tensor(float(not torch.isfinite(loss).all()), device=device)
            if world > 1:
                dist.all_reduce(bad)
            if bad.item() > 0:
                names = [dataset.frames[int(i)].frame for i in batch["index"].tolist()]
                raise FloatingPointError(
                    f"{config.method}: non-finite loss {loss.item()} at epoch {epoch + 1}, step {step + 1} "
                    f"(rank {rank}), frames {names} of {prepared} split {config.split!r}; "
                    "check those frames' normals/labels or lower the learning rate")
            for o in optimizers:
                o.zero_grad(set_to_none=True)
            loss.backward()
            for o in optimizers:
                o.step()
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            steps += 1
            bar.set_postfix(loss=f"{loss.item():.4f}")
        for s in schedulers:
            s.step()
        counts = {k: steps for k in sums}
        if world > 1:  # loss keys may differ between ranks (e.g. a CE term only with labelled frames)
            gathered: list[Any] = [None] * world
            dist.all_gather_object(gathered, (sums, steps))
            sums, counts = {}, {}
            for part, n in gathered:
                for k, v in part.items():
                    sums[k], counts[k] = sums.get(k, 0.0) + v, counts.get(k, 0) + n
        row: dict[str, float] = {"epoch": epoch + 1, **{k: sums[k] / max(1, counts[k]) for k in sorted(sums)}}
        for k, o in enumerate(optimizers):
            row[f"lr{k}"] = o.param_groups[0]["lr"]
        row["seconds"] = round(time.perf_counter() - t0, 3)
        if monitor is not None:
            method.eval()
            pred = method.predict({k: v.to(device) for k, v in monitor.items()})["prob"] > 0.5
            ious = [_iou(pred[i].cpu(), monitor["label"][i]) for i in range(pred.shape[0])]
            row["train_iou"] = float(np.nanmean(ious)) if ious and not all(math.isnan(x) for x in ious) else ""
        history.append(row)
        if writer:
            save_checkpoint(out / "last.pt", payload(epoch + 1, history, resumable=True))
            write_text(out / "history.csv", _history_csv(history))
            print(f"{config.method} epoch {epoch + 1}/{config.epochs}: loss {row.get('loss', float('nan')):.4f}, "
                  f"train IoU {row.get('train_iou', '')}, {row['seconds']:.1f} s")
    if writer:
        save_checkpoint(out / "model.pt", payload(config.epochs, history))
        print(f"{config.method}: trained {config.epochs} epochs on {len(frames)} frames "
              f"({len(labelled)} labelled) -> {out / 'model.pt'}")
    if world > 1:
        dist.barrier()
    return TrainResult(out, out / "model.pt", history, True)


def _monitor_batch(prepared: Path, config: TrainConfig, size: tuple[int, int], n_frames: int
                   ) -> dict[str, torch.Tensor] | None:
    """Up to ``monitor_frames`` train frames with GT, stacked into one batch (None when there are none)."""
    if config.monitor_frames <= 0:
        return None
    full = PreparedDataset(prepared, config.split, size)
    picks = [i for i in range(n_frames) if full.frames[i].has_label][: config.monitor_frames]
    if not picks:
        return None
    samples = [full[i] for i in picks]
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


def _resume(path: Path, config: TrainConfig, method: Method, optimizers: list[Any], schedulers: list[Any]
            ) -> tuple[int, list[dict[str, float]]]:
    """Restore weights, optimisers, schedulers and RNG from ``last.pt``; check it is the same run."""
    ckpt = load_checkpoint(path)
    for key, mine in (("method", config.method), ("method_params", to_dict(method.config)),
                      ("input_size", list(config.input_size)), ("label_fraction", config.labels)):
        if ckpt.get(key) != mine:
            raise DataError(path, f"a resume state of the same run ({key} = {mine!r})", f"{key} = {ckpt.get(key)!r}",
                            "use another --out or drop --resume")
    if "optimizers" not in ckpt:
        raise DataError(path, "a resume state (last.pt, with optimiser state)", "a final model without one")
    method.load_state_dict(ckpt["state_dict"])
    for o, state in zip(optimizers, ckpt["optimizers"], strict=True):
        o.load_state_dict(state)
    for s, state in zip(schedulers, ckpt["schedulers"], strict=True):
        s.load_state_dict(state)
    torch.set_rng_state(ckpt["rng"])
    print(f"resuming {config.method} from {path} after epoch {ckpt['epoch']}")
    return int(ckpt["epoch"]), list(ckpt.get("history", []))
