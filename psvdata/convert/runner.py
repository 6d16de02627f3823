"""The incremental, atomic conversion run and its manifest: :func:`convert` for any registered dataset.

Per frame the dataset's module (:mod:`psvdata.convert.registry`) reads the raw files and computes depth,
SNE normals, label and calib in memory; this module decides which frames to (re)do, writes them atomically
and keeps ``index.csv``, ``manifest.json`` and the per-frame records.

Re-runs (decision): each converted frame gets a record ``records/<split>/<frame>.json`` (written after
its files) holding the run's *fingerprint* (a hash of dataset, raw root, software version and
``parameters``: the resolved config without the run options ``jobs`` / ``on_error``, which do not change
outputs), the SHA-256 of every raw file the frame is made of, and its ``index.csv`` row. A frame is *up
to date*, and neither read nor written, when its record has this run's fingerprint, the same source
contents (modification times are not trusted: ``cp -p`` or unzip restore old ones) and every output file
exists. A run first writes ``manifest.json`` with ``status: "running"`` and removes ``index.csv``; the
index is written at the end from the records of this run's fingerprint only, so it never describes files
written under other parameters. After a complete run, files under ``<split>/<modality>/`` and
``records/<split>/`` that the new index does not list (frames of other parameters, skipped frames,
leftovers of an interrupted run) are removed.

Failures: every frame is computed fully in memory before its first file is written, and each file is
written atomically. With ``on_error="fail"`` the first bad frame stops the run (frames already started
finish): the frames finished are listed in ``index.partial.csv`` (a rerun reuses them through their
records) while ``index.csv`` stays absent, so nothing downstream can load the folder as complete
(manifest ``status: "failed"`` with the error), and the error is raised; with ``on_error="skip"``
the frame is left out and recorded under ``skipped`` with its error text. SIGINT / SIGTERM stop the
workers at once (status ``"interrupted"``, same partial index) and raise :class:`ConvertInterrupted`;
workers also exit by themselves when the parent dies (kill -9), so no process outlives a run. A run
that does not complete removes the outputs of the frames it was to redo and did not finish.

Paths in ``index.csv``: prepared files relative to the prepared folder, ``src_*`` relative to the raw
root (recorded in the manifest), ``""`` where a frame has no such file.

Many machines (decision; :mod:`psvdata.convert.shards`): ``shard=(I, N)`` converts every N-th planned frame
into its own complete prepared folder ``OUT/shards/IIII-of-NNNN``; ``merge=True`` links the N shards into
``OUT`` and finishes as a run in which every frame must already be up to date: a missing shard, one that
did not complete, or frames converted with other parameters or another raw root are an error, so the
merged index is exactly that of one run on one machine. Every shard must see the raw tree under the same
path (it is part of the fingerprint).
"""

from __future__ import annotations

import hashlib
import json
import os
from contextlib import closing
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from psvdata import __version__
from psvdata.config import to_dict
from psvdata.convert.frame import FrameJob, output_paths, rel_path, write_frame
from psvdata.convert.registry import compute_frame, config_class, converter, make_config, make_reader, plan
from psvdata.convert.shards import check_shard, link_shards, shard_folder
from psvdata.convert.workers import ConvertInterrupted, interruptible, run_jobs
from psvdata.errors import ConfigError, DataError
from psvdata.io import ensure_dir, missing_reason, write_json, write_text
from psvdata.layout import INDEX_COLUMNS, INDEX_FILE, MANIFEST_FILE, MODALITIES, PARTIAL_INDEX_FILE
from psvdata.readers.base import RawFrame

RUN_KEYS = ("jobs", "on_error")  # run options: recorded in the manifest, do not affect outputs
PREPARED_SPLITS = ("train", "val", "test", "benchmark")
RECORDS_DIR = "records"  # <prepared>/records/<split>/<frame>.json: fingerprint, source hashes, index row


def fingerprint(dataset: str, root: Path, params: dict[str, Any]) -> str:
    """Hex digest of everything that decides a frame's outputs besides its raw files: dataset, raw root,
    software version and the parameters (the resolved config without the run options)."""
    text = json.dumps({"dataset": dataset, "root": str(root), "psvdata_version": __version__, "parameters": params},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def source_hashes(frame: RawFrame, root: Path) -> dict[str, str]:
    """SHA-256 of every raw file the frame is made of, by path relative to ``root``."""
    out = {}
    for path in frame.sources():
        if not path.is_file():
            raise DataError(path, "a readable raw file", missing_reason(path))
        try:
            with open(path, "rb") as f:
                out[rel_path(path, root)] = hashlib.file_digest(f, "sha256").hexdigest()
        except OSError as exc:
            raise DataError(path, "a raw file this user can read", exc.strerror or str(exc),
                            "check the file's permissions") from exc
    return out


def _record_path(out: Path, job: FrameJob) -> Path:
    return out / RECORDS_DIR / job.split / f"{job.frame.frame}.json"


def _record_row(out: Path, job: FrameJob, fp: str, sources: dict[str, str]) -> dict[str, Any] | None:
    """The index row of the frame's record when it is up to date (same fingerprint, same source contents,
    every output present), else None."""
    path = _record_path(out, job)
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("fingerprint") != fp or record.get("sources") != sources:
        return None
    row = record.get("row")
    if not isinstance(row, dict) or set(row) != set(INDEX_COLUMNS):
        return None
    if not all((out / row[m]).is_file() for m in MODALITIES if row[m]):
        return None
    return row


def _process(dataset: str, job: FrameJob, config: Any, root: Path, out: Path, fp: str,
             device: str | None = None) -> tuple[str, Any]:
    """Worker: convert one frame (SNE on ``device`` when given), then write its record; ("ok", row) or
    ("error", DataError fields) (DataError does not survive pickling)."""
    try:
        sources = source_hashes(job.frame, root)
        arrays = compute_frame(dataset, job, config, with_normals=device is None)
        if device is not None:
            import torch

            from psvdata.geometry.normals import sne_normals

            depth = torch.from_numpy(np.ascontiguousarray(arrays.depth, np.float32))[None, None].to(device)
            normals = sne_normals(depth, np.asarray(arrays.calib["K"]), horizon_mask=config.horizon_mask)
            arrays.normals = normals[0].cpu().numpy()
        row = write_frame(out, root, job, arrays)
        write_json(_record_path(out, job), {"fingerprint": fp, "sources": sources, "row": row})
        return "ok", row
    except DataError as exc:
        return "error", (str(exc.path), exc.expected, exc.found, exc.hint)
    except OSError as exc:
        return "error", (str(exc.filename or job.frame.image_path), "a readable input and a writable output",
                         exc.strerror or str(exc), "")


@dataclass
class ConvertResult:
    """What a conversion did: frames written, up to date and skipped (with reasons), counts per split."""

    dataset: str
    out: Path
    written: int
    up_to_date: int
    skipped: list[dict[str, str]]
    counts: dict[str, int]

    def summary(self) -> str:
        """One line: written / up to date / skipped -> where (counts per split)."""
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        return (f"convert {self.dataset}: {self.written} frames written, {self.up_to_date} up to date, "
                f"{len(self.skipped)} skipped -> {self.out} ({counts or 'no frames'})")


def convert(dataset: str, root: str | Path, out: str | Path, config: Any = None, *,
            progress: bool = True, shard: tuple[int, int] | None = None, merge: bool = False,
            device: str | None = None) -> ConvertResult:
    """Convert the raw tree ``root`` of ``dataset`` into the prepared folder ``out``.

    Args:
        dataset: one of ``DATASETS`` (:mod:`psvdata.convert.registry`).
        root: raw tree (layout in the reader's docstring).
        out: prepared folder (created; layout in :mod:`psvdata.layout`).
        config: the dataset's ``*ConvertConfig`` (None: defaults).
        progress: show a tqdm bar.
        shard: ``(I, N)``: convert only shard I of N, into ``out/shards/IIII-of-NNNN`` (module docstring).
        merge: gather the N shards of ``out/shards`` into ``out`` (every frame must come from a shard).
        device: a torch device (``cuda``, ``cuda:1``, ``cpu``) for SNE, one frame at a time in this process
            (``jobs`` must be 1): the torch estimator of :func:`psvdata.geometry.sne_normals`, whose normals
            match the CPU kernel's to float32 rounding. None: SNE on the CPU in each worker.
    Returns:
        A :class:`ConvertResult`.
    Raises:
        DataError: bad raw input (``on_error="fail"``), a root in the wrong layout, or an output folder
            that cannot be written.
        ConvertInterrupted: SIGINT / SIGTERM (the finished frames are kept, see the module docstring).
    """
    cls = config_class(dataset)
    config = make_config(dataset) if config is None else config
    if not isinstance(config, cls):
        raise TypeError(f"config for {dataset} must be a {cls.__name__}, got {type(config).__name__}")
    if shard is not None and merge:
        raise ConfigError("convert: shard and merge exclude each other (run the shards, then merge)")
    if device is not None and config.jobs > 1:
        raise ConfigError(f"convert: device {device} runs SNE in this process, expected jobs 1, got {config.jobs}")
    root, out = Path(root).resolve(), Path(out).resolve()
    reader = make_reader(dataset, root, config)
    jobs = plan(dataset, reader, config)
    if not jobs:
        raise DataError(root, f"at least one {dataset} frame to convert", "no frames",
                        "check the layout and the category / city filters")
    run: dict[str, Any] = {}
    if shard is not None:
        out, run["shard"] = shard_folder(out, shard), list(check_shard(shard))
        jobs = jobs[run["shard"][0] - 1 :: run["shard"][1]]
    elif merge:
        run["merged_shards"] = link_shards(out)
    if device is not None:
        run["device"] = device
    ensure_dir(out)
    full = to_dict(config)
    params = {k: v for k, v in full.items() if k not in RUN_KEYS}
    fp = fingerprint(dataset, root, params)
    manifest: dict[str, Any] = {
        "dataset": dataset, "root": str(root), "psvdata_version": __version__, "parameters": params,
        "fingerprint": fp, "run": {k: full[k] for k in RUN_KEYS} | run,
    }
    write_json(out / MANIFEST_FILE, manifest | {"status": "running"})  # first: nothing reads the folder as complete
    (out / INDEX_FILE).unlink(missing_ok=True)

    rows: dict[tuple[str, str], dict[str, Any]] = {}
    hashes: dict[tuple[str, str], dict[str, str] | None] = {}  # raw contents as this run found them
    todo: list[FrameJob] = []
    skipped: list[dict[str, str]] = []
    failures: list[DataError] = []
    with interruptible():
        try:
            for job in jobs:
                key = (job.split, job.frame.frame)
                try:
                    hashes[key] = source_hashes(job.frame, root)
                except DataError:
                    hashes[key] = None  # an unreadable source: the conversion reports it
                row = None if hashes[key] is None else _record_row(out, job, fp, hashes[key])
                if row is not None:
                    rows[key] = row
                else:
                    todo.append(job)
            up_to_date = len(rows)
            if merge and todo:
                failures.append(DataError(out, "an up-to-date frame from a shard for every planned frame",
                                          f"{len(todo)} of {len(jobs)} frames missing or converted with other "
                                          f"parameters or raw root (first: {todo[0].split}/{todo[0].frame.frame})",
                                          "run the shards with the same parameters and --root, then merge again"))
                todo = []
            with tqdm(total=len(jobs), initial=up_to_date, desc=f"convert {dataset}", unit="frame",
                      disable=not progress) as bar:
                work = partial(_process, dataset, config=config, root=root, out=out, fp=fp, device=device)
                with closing(run_jobs(work, todo, config.jobs, stop=lambda: bool(failures))) as results:
                    for job, status, value in results:
                        if status == "ok":
                            rows[(job.split, job.frame.frame)] = value
                        elif config.on_error == "skip":
                            skipped.append({"frame": job.frame.frame, "split": job.split,
                                            "error": str(DataError(*value))})
                        else:
                            failures.append(DataError(*value))
                        bar.update(1)
        except ConvertInterrupted as exc:
            _finish(out, manifest | {"status": "interrupted", "error": str(exc)}, rows, skipped, todo, hashes)
            raise
    if failures:
        _finish(out, manifest | {"status": "failed", "error": str(failures[0])}, rows, skipped, todo, hashes)
        raise failures[0]
    counts = _finish(out, manifest | {"status": "complete"}, rows, skipped, todo, hashes)
    _remove_stale(out, rows)
    return ConvertResult(dataset, out, len(rows) - up_to_date, up_to_date, skipped, counts)


def _finish(out: Path, manifest: dict[str, Any], rows: dict[tuple[str, str], dict[str, Any]],
            skipped: list[dict[str, str]], todo: list[FrameJob],
            hashes: dict[tuple[str, str], dict[str, str] | None]) -> dict[str, int]:
    """Write the index (``index.csv`` when complete, else ``index.partial.csv``) from the frames of this
    run's parameters, then the manifest; returns the counts per split. A run that did not complete first
    adds the frames a worker finished (record written) whose result had not arrived, and removes the
    outputs of the frames it was to redo and did not finish (none is half-written or stale)."""
    complete = manifest["status"] == "complete"
    if not complete:
        for job in todo:
            key = (job.split, job.frame.frame)
            if key in rows:
                continue
            sources = hashes.get(key)
            row = None if sources is None else _record_row(out, job, manifest["fingerprint"], sources)
            if row is not None:
                rows[key] = row
                continue
            for rel in output_paths(job).values():
                (out / rel).unlink(missing_ok=True)
            _record_path(out, job).unlink(missing_ok=True)
        for folder in _output_folders(out):  # temporary files of workers stopped mid-write
            for path in folder.glob(".*.tmp"):
                path.unlink(missing_ok=True)
    index = pd.DataFrame(sorted(rows.values(), key=lambda r: (r["split"], r["frame"])), columns=list(INDEX_COLUMNS))
    counts = {str(k): int(v) for k, v in index["split"].value_counts().sort_index().items()}
    labelled_splits = index.loc[index["has_label"].astype(bool), "split"]
    labelled = {str(k): int(v) for k, v in labelled_splits.value_counts().sort_index().items()}
    extra = converter(manifest["dataset"]).manifest_extra
    if extra is not None:  # dataset-specific summary fields (KITTI: frames per depth source)
        manifest = manifest | extra(index)
    write_text(out / (INDEX_FILE if complete else PARTIAL_INDEX_FILE), index.to_csv(index=False))
    write_json(out / MANIFEST_FILE, manifest | {"counts": counts, "labelled": labelled, "frames": len(index),
                                                "skipped": skipped})
    if complete:
        (out / PARTIAL_INDEX_FILE).unlink(missing_ok=True)
    return counts


def _remove_stale(out: Path, rows: dict[tuple[str, str], dict]) -> None:
    """Delete the files under ``<split>/<modality>/`` and ``records/<split>/`` that no row of the new index lists."""
    keep = {row[m] for row in rows.values() for m in MODALITIES if row[m]}
    keep |= {f"{RECORDS_DIR}/{split}/{frame}.json" for split, frame in rows}
    for folder in _output_folders(out):
        for path in folder.iterdir():
            if path.is_file() and path.relative_to(out).as_posix() not in keep:
                os.remove(path)


def _output_folders(out: Path) -> list[Path]:
    """The existing folders this converter writes frames and records into."""
    folders = [out / split / m for split in PREPARED_SPLITS for m in MODALITIES]
    return [f for f in folders + [out / RECORDS_DIR / split for split in PREPARED_SPLITS] if f.is_dir()]
