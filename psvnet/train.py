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
``select: best_val`` keeps the weights of the best validation IoU (the baselines' published recipes), for
every method's labelled runs; a 0 % run keeps its last weights (:func:`~psvnet.train_config.checkpoint_rule`);
``last`` keeps the final ones.

Run directory contract::

    RUNDIR/model.pt      final (selected) checkpoint, psvnet.checkpoint.load_method; its ``training``
                         dict is the run's summary (see :func:`training_summary`)
    RUNDIR/last.pt       resume state, written after the epoch that reaches a multiple of
                         ``RESUME_EVERY_STEPS`` optimiser steps, after an epoch when ``RESUME_EVERY_S``
                         have passed since the last write, and after the last epoch (not after every
                         epoch: a 1 % run has one step per epoch, and rewriting a 300 MB state 200 times
                         cost more than its training)
    RUNDIR/history.csv   one row per epoch: epoch, step (cumulative), mean of every loss term over the
                         epoch's steps, lr<k> of each optimiser, seconds, train_iou, val_iou (empty
                         where not monitored)
    RUNDIR/live/         the same curves through dvclive (``metrics.json``, ``plots/metrics/*.tsv``):
                         ``dvc plots show``/``diff`` and ``dvc exp show`` read them
    RUNDIR/config.json   resolved config, method params, frames, git revision, ``trained``, warnings
    RUNDIR/.lock         held by the training writing the folder (pid, host, start), removed at its end

One run folder, one run (see docs/bad-input.md): the writer (rank 0) holds ``RUNDIR/.lock`` for the whole
run, so a second training into the folder fails at once naming the holder's pid; a lock whose process no
longer runs is taken over. Every training frame is read (and cached) before the folder is touched, so a
damaged input (normals, labels) fails the run before it writes anything. Before writing anything a fresh run
removes the earlier run's files (the files above, and leftover ``*.tmp`` of an interrupted write); a resumed
run keeps them but ``model.pt``, which it rewrites at its end. A resume whose prior, method, params, input
size, labels or frames differ from ``last.pt``'s is refused before anything is written; ``--resume`` without
``last.pt`` says so and starts from scratch.

Reproducibility: the method is built right after seeding; the shuffle of epoch ``e`` is seeded with
``seed + e``; monitoring runs under a forked RNG, so it never changes the training trajectory;
torch's RNG state is saved in ``last.pt`` and restored by ``--resume``.

Distributed: launched by ``torchrun`` (env ``WORLD_SIZE`` > 1) it joins a process group (gloo on
CPU, nccl on CUDA), shards frames with a DistributedSampler and wraps the method in
DistributedDataParallel (``find_unused_parameters=True``), rebuilt whenever the set of trainable
parameters changes (PSV-Net's Net-I freeze). Only rank 0 monitors and writes.

Length (~500 lines): the loop, resume, DDP and the run-folder lock; the config is :mod:`psvnet.train_config`, what is
monitored and recorded :mod:`psvnet.train_monitor`.
"""

from __future__ import annotations

import copy
import math
import os
import random
import shutil
import signal
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Subset
from torch.utils.data.distributed import DistributedSampler
from tqdm import tqdm

from psvdata.config import to_dict
from psvdata.errors import DataError
from psvdata.io import write_json, write_text
from psvdata.layout import INDEX_FILE
from psvdata.prior import load_prior
from psvnet.checkpoint import git_revision, load_checkpoint, save_checkpoint
from psvnet.data import PreparedDataset, labelled_subset, validation_subset
from psvnet.methods import build_method
from psvnet.methods.base import Method
from psvnet.train_config import TrainConfig, TrainResult, checkpoint_rule
from psvnet.train_monitor import (
    LiveCurves,
    history_csv,
    mean_iou,
    recalibrate_batchnorm,
    stack_frames,
    training_summary,
)

RESUME_EVERY_STEPS = 25  # last.pt is rewritten after the epoch reaching a multiple of this many steps
RESUME_EVERY_S = 60.0  # ... or after an epoch when this long has passed since the last write (and after the last)
LOCK_FILE = ".lock"
RUN_FILES = ("model.pt", "last.pt", "history.csv", "config.json", "live")
"""What ``psvnet train`` writes into a run folder (a fresh run removes them first)."""
RESUME_KEYS = ("prepared", "dataset", "split", "seed", "label_seed", "batch_size", "val_fraction", "select")
"""Settings a resumed run must share with its ``last.pt`` (the budget may grow: a resume may train on)."""


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)


def _dist_info() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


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
        if rank != 0:
            return _Run(config, device, rank, world).run()
        with run_lock(Path(config.out)):
            return _Run(config, device, rank, world).run()
    finally:
        if distributed and dist.is_initialized():
            dist.destroy_process_group()


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    except OSError:
        return False
    return True


def _read_lock(path: Path) -> tuple[int | None, str, str]:
    """(pid, host, started) of a lock file; pid None when unreadable or malformed."""
    try:
        parts = path.read_text().split()
    except OSError:
        return None, "", ""
    try:
        pid = int(parts[0])
    except (IndexError, ValueError):
        return None, "", ""
    return pid, parts[1] if len(parts) > 1 else "", parts[2] if len(parts) > 2 else ""


def _terminate(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


@contextmanager
def run_lock(out: Path) -> Iterator[Path]:
    """Hold ``out/.lock`` (created with O_CREAT | O_EXCL, holding pid, host and start time) while the block runs.

    A lock of a running process (on this host, or of another host: its liveness cannot be checked) is a
    DataError naming the folder and the pid; one whose process no longer runs is taken over (logged). The
    lock is removed when the block ends, also on an error, Ctrl-C or SIGTERM (turned into exit code 143
    while the lock is held); a folder the lock created and nothing else filled is removed with it.
    """
    from psvdata.io import ensure_dir

    created = not out.exists()
    ensure_dir(out)
    lock = out / LOCK_FILE
    host = socket.gethostname()
    started = time.strftime("%Y-%m-%dT%H:%M:%S")
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pid, holder_host, since = _read_lock(lock)
            other_host = holder_host not in ("", host)
            if pid is not None and (other_host or _pid_running(pid)):
                where = f" on host {holder_host}" if other_host else ""
                raise DataError(out, "a run folder no other training is writing",
                                f"{lock} held by running process {pid}{where}"
                                + (f" (started {since})" if since else ""),
                                "wait for that training to end or use another --out; remove the lock file only if "
                                "that process is not a psvnet training") from None
            print(f"taking over the stale lock {lock} of process {pid if pid is not None else '?'} "
                  "(no longer running)")
            try:
                lock.unlink()
            except FileNotFoundError:
                pass
            continue
        with os.fdopen(fd, "w") as f:
            f.write(f"{os.getpid()} {host} {started}\n")
        break
    else:
        raise DataError(out, "a run folder no other training is writing", f"{lock} taken by another process")
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        yield lock
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
        if _read_lock(lock)[0] == os.getpid():
            lock.unlink(missing_ok=True)
        if created:
            try:
                out.rmdir()  # only when empty: a run that failed before writing anything
            except OSError:
                pass


def _clear(out: Path, names: tuple[str, ...] | list[str], why: str) -> None:
    """Remove the files / folders ``names`` of ``out`` that exist; one log line naming them."""
    removed = []
    for name in names:
        path = out / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()
        else:
            continue
        removed.append(name)
    if removed:
        print(f"removed {why} in {out}: {', '.join(removed)}")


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
        for i in self.frames:  # read (and cache) every training frame now: a damaged file (truncated or non-finite
            self.dataset[i]  # normals, a label value outside 0 / 1 / 255) fails here, before the folder is touched
        per_rank = math.ceil(len(self.frames) / world) if self.frames else 0
        self.steps_per_epoch = math.ceil(per_rank / config.batch_size) if per_rank else 0
        self.epochs = (config.epochs if config.epochs is not None
                       else math.ceil(config.steps / self.steps_per_epoch) if self.steps_per_epoch else 0)
        self.optimizers = self.method.make_optimizers()
        full_epoch_steps = math.ceil(math.ceil(len(pool) / world) / config.batch_size) if pool else 1
        self.schedulers = self.method.make_schedulers(self.optimizers, max(1, self.epochs),
                                                      max(1, self.steps_per_epoch), full_epoch_steps)
        self.warnings = self.method.schedule_warnings(self.epochs, self.steps_per_epoch) if self.epochs else []
        self.select = checkpoint_rule(config.select, config.labels, bool(self.val))
        if self.select != config.select and config.labels > 0:  # a 0 % run keeps its last weights by rule: no warning
            self.warnings.append("select best_val without validation frames: the last weights are kept")
        full = PreparedDataset(prepared, config.split, self.size)  # labels visible: monitors only
        self.monitor = stack_frames(full, [i for i in self.frames if has_label[i]][: config.monitor_frames])
        self.val_batch = stack_frames(full, self.val)
        self.bn_batch = stack_frames(self.dataset, self.frames[: config.bn_frames]) if config.bn_frames else None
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
            _clear(out, sorted(p.name for p in out.glob("*.tmp")), "leftover temporary files of an interrupted write")
        start = 0
        if config.resume and self.mode != "none":
            if (out / "last.pt").is_file():
                start = self._resume(out / "last.pt")  # refuses another run before anything is written
            else:
                print(f"nothing to resume in {out} (no last.pt): starting from scratch")
        if self.writer:
            _clear(out, RUN_FILES if start == 0 else ("model.pt",),
                   "the earlier run's files" if start == 0 else "the model.pt this resumed run rewrites")
            write_json(out / "config.json", self.resolved)
        if self.mode == "none":
            if self.writer:
                save_checkpoint(out / "model.pt", self.payload(0))
                write_text(out / "history.csv", "epoch\n")
            print(f"{config.method}: nothing to train at labels={config.labels}; untrained model -> {out / 'model.pt'}")
            return TrainResult(out, out / "model.pt", [], False)
        live = LiveCurves(out if self.writer else None, resume=start > 0, after_epoch=start)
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
                done = (epoch + 1) * self.steps_per_epoch
                due = done // RESUME_EVERY_STEPS > (done - self.steps_per_epoch) // RESUME_EVERY_STEPS
                if epoch + 1 == self.epochs or due or time.monotonic() - saved >= RESUME_EVERY_S:
                    save_checkpoint(out / "last.pt", self.payload(epoch + 1, resumable=True))
                    saved = time.monotonic()
                write_text(out / "history.csv", history_csv(self.history))
                print(f"{config.method} epoch {epoch + 1}/{self.epochs} (step {row['step']}): loss "
                      f"{row.get('loss', float('nan')):.4f}, train IoU {row.get('train_iou', '')}, val IoU "
                      f"{row.get('val_iou', '')}, {row['seconds']:.1f} s")
        live.end()
        if self.writer:
            if self.selected is not None and self.select == "best_val":  # selected only with validation frames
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
        if self.select == "best_val" and val is not None and (self.selected is None or val > self.selected["val_iou"]):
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
        stored_prior = ckpt.get("prior")
        if (stored_prior is None) != (self.prior is None) or (
                self.prior is not None and not np.array_equal(np.asarray(stored_prior), self.prior)):
            changed.append(f"prior: {stored_config.get('prior')!r} -> {config.prior!r} (the arrays differ)")
        for key in ("n_frames", "labelled_frames", "val_frames"):  # the prepared folder's frames
            if key in stored_config and stored_config[key] != self.resolved[key]:
                changed.append(f"{key} of {config.prepared}: changed since the interrupted run")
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
