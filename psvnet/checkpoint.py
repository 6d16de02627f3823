"""Checkpoints: weights plus everything needed to rebuild the method, resume training and say where
the weights came from.

A checkpoint is a ``torch.save`` dict with keys:
    ``format`` (int), ``psvnet_version``, ``torch_version``, ``git_rev``, ``saved_at`` (UTC, ISO 8601),
    ``data`` (where the training data came from, see :func:`data_record`; None when unknown),
    ``method`` (registry name), ``method_params`` (dict for the method's Config), ``input_size``
    [H, W], ``prior`` ((H, W) float32 ndarray or None), ``train_config`` (resolved dict),
    ``dataset``, ``label_fraction``, ``epoch`` (epochs completed), ``state_dict``, optionally
    ``history`` (per-epoch training rows) and, in resumable checkpoints, ``optimizers`` /
    ``schedulers`` (lists of state dicts) and ``rng``.
Writes are atomic. Metrics are not stored (they are measured after training); :func:`info` collects
them from the run directory and from the ``metrics.json`` files of ``psvnet evaluate``.

Formats: 1 had no ``torch_version``, ``saved_at`` and ``data``; 2 adds them. Both load (format 1 as
if those keys were None); any other value gives a message saying which psvnet wrote the file.
"""

from __future__ import annotations

import csv
import datetime
import json
import subprocess
from pathlib import Path
from typing import Any

import torch

from psvdata.errors import DataError
from psvdata.io import atomic_path, missing_reason
from psvdata.layout import MANIFEST_FILE
from psvnet import __version__
from psvnet.methods import build_method
from psvnet.methods.base import Method

FORMAT = 2
READABLE_FORMATS = (1, 2)
PROVENANCE_KEYS = ("torch_version", "saved_at", "data")  # added by format 2
METRICS_FILE = "metrics.json"  # written by psvnet evaluate
HISTORY_FILE = "history.csv"  # written by psvnet train into the run directory

HORIZON_MASK_DATASETS = ("kitti",)  # psvdata convert's default: the SNE horizon mask is on for KITTI only


def git_revision(cwd: str | Path | None = None) -> str:
    """The current git commit (with ``-dirty`` when the tree has changes), or ``unknown``."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, check=True).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def data_record(train_config: dict[str, Any] | None) -> dict[str, Any] | None:
    """Where the training data came from: the prepared folder of ``train_config["prepared"]`` and, when
    its ``manifest.json`` (``psvdata convert``) is readable, the raw root, conversion parameters and
    frame counts recorded there. None without a ``prepared`` entry."""
    prepared = (train_config or {}).get("prepared")
    if not prepared:
        return None
    record: dict[str, Any] = {"prepared": str(prepared), "split": (train_config or {}).get("split")}
    try:
        manifest = json.loads((Path(prepared) / MANIFEST_FILE).read_text())
    except (OSError, ValueError):
        return record
    if isinstance(manifest, dict):
        record.update(raw_root=manifest.get("root"), raw_dataset=manifest.get("dataset"),
                      convert=manifest.get("parameters"), counts=manifest.get("counts"),
                      labelled=manifest.get("labelled"), psvdata_version=manifest.get("psvdata_version"))
    return record


def training_horizon_mask(ckpt: dict[str, Any]) -> bool:
    """Whether the checkpoint's training normals used SNE's horizon mask: the ``horizon_mask`` of the
    conversion recorded in its data record, else True for KITTI-trained checkpoints (psvdata convert's
    default), False otherwise."""
    convert = (ckpt.get("data") or {}).get("convert") or {}
    return bool(convert.get("horizon_mask", ckpt.get("dataset") in HORIZON_MASK_DATASETS))


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """Atomically save a checkpoint dict (see module docstring); adds format, versions, the git revision of
    the psvnet source (not of the working directory), time and the data record (keys in ``payload`` win)."""
    saved_at = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    payload = {"format": FORMAT, "psvnet_version": __version__, "torch_version": torch.__version__,
               "git_rev": git_revision(Path(__file__).resolve().parent), "saved_at": saved_at,
               "data": data_record(payload.get("train_config")), **payload}
    with atomic_path(path, suffix=".pt.tmp") as tmp:
        torch.save(payload, tmp)


def _check_format(path: Path, ckpt: Any) -> dict[str, Any]:
    """``ckpt`` upgraded to the current keys, or a DataError saying what wrote it and what to do."""
    if not isinstance(ckpt, dict):
        raise DataError(path, f"a psvnet checkpoint (a dict of format {FORMAT})", f"a {type(ckpt).__name__}",
                        "a bare model or state_dict cannot be rebuilt; save it with psvnet.checkpoint.save_checkpoint")
    fmt = ckpt.get("format")
    if "method" not in ckpt or fmt is None:
        keys = sorted(map(str, ckpt))[:8]
        raise DataError(path, f"a psvnet checkpoint of format {FORMAT} (keys format, method, state_dict, ...)",
                        f"a dict without {'format' if fmt is None else 'method'} (keys {keys})",
                        "this is not a checkpoint written by `psvnet train`")
    if fmt not in READABLE_FORMATS:
        writer = f"psvnet {ckpt.get('psvnet_version', '?')}, git {ckpt.get('git_rev', 'unknown')}"
        older = isinstance(fmt, int) and fmt < min(READABLE_FORMATS)
        hint = ("re-train with `psvnet train`, or load it with the psvnet that wrote it (git checkout of that "
                "revision)") if older else "upgrade psvnet to read it"
        raise DataError(path, f"a psvnet checkpoint of format {' or '.join(map(str, READABLE_FORMATS))}",
                        f"format {fmt!r} written by {writer}, {'an older' if older else 'a newer'} format", hint)
    return {**dict.fromkeys(PROVENANCE_KEYS), **ckpt}


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint dict with a clear error for a missing, foreign or unreadable-format file, or a folder."""
    path = Path(path)
    if path.is_dir():
        inside = path / "model.pt"
        raise DataError(path, "a psvnet checkpoint file (model.pt written by `psvnet train`)", "a directory",
                        f"pass {inside}" if inside.is_file() else "pass the model.pt file of a training run")
    if not path.is_file():
        raise DataError(path, "a psvnet checkpoint (.pt) written by `psvnet train`", missing_reason(path))
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # torch raises many types for foreign or truncated files
        raise DataError(path, "a psvnet checkpoint (.pt)", f"a file torch cannot load ({exc})") from exc
    return _check_format(path, ckpt)


def load_method(path: str | Path, map_location: str | torch.device = "cpu",
                expect_method: str | None = None) -> tuple[Method, dict[str, Any]]:
    """Rebuild the method stored in a checkpoint, load its weights, put it in eval mode."""
    ckpt = load_checkpoint(path, map_location)
    if expect_method is not None and ckpt["method"] != expect_method:
        raise DataError(path, f"a checkpoint of method {expect_method!r}", f"method {ckpt['method']!r}")
    method = build_method(ckpt["method"], ckpt["method_params"], tuple(ckpt["input_size"]), ckpt.get("prior"))
    try:
        method.load_state_dict(ckpt["state_dict"])
    except RuntimeError as exc:
        raise DataError(path, f"weights matching method {ckpt['method']!r} with its stored config",
                        f"incompatible weights ({str(exc).splitlines()[0]})") from exc
    method.to(map_location).eval()
    return method, ckpt


def _evaluations(path: Path, evals: Path | None) -> list[dict[str, Any]]:
    """Summaries of the ``metrics.json`` files beside ``path`` or under ``evals`` that score ``path``."""
    target = path.resolve()
    candidates = sorted(path.parent.glob(METRICS_FILE))
    if evals is not None and evals.is_dir():
        candidates += sorted(evals.rglob(METRICS_FILE))
    out = []
    for file in dict.fromkeys(candidates):
        try:
            m = json.loads(file.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(m, dict) or not m.get("checkpoint"):
            continue
        if Path(m["checkpoint"]).resolve() != target:  # relative paths from the current folder (the repo root)
            continue
        per_image, pooled, kitti = m.get("per_image") or {}, m.get("pooled") or {}, m.get("kitti") or {}
        out.append({
            "file": str(file), "test_dataset": m.get("test_dataset"), "split": m.get("split"), "head": m.get("head"),
            "data_source": m.get("data_source"), "n_images": m.get("n_images"),
            "miou": (per_image.get("iou") or {}).get("mean"), "miou_std": (per_image.get("iou") or {}).get("std"),
            "pooled_iou": pooled.get("iou"),
            "maxF_perspective": (kitti.get("perspective") or {}).get("maxF"),
            "maxF_bev": (kitti.get("bev") or {}).get("maxF"),
        })
    return out


def _last_training_row(ckpt: dict[str, Any], run_dir: Path) -> dict[str, Any] | None:
    history = ckpt.get("history")
    if history:
        return dict(history[-1])
    try:
        rows = list(csv.DictReader((run_dir / HISTORY_FILE).read_text().splitlines()))
    except OSError:
        return None
    return {k: _number(v) for k, v in rows[-1].items()} if rows else None


def _number(text: str | None) -> float | None:
    try:
        return float(text) if text not in (None, "") else None
    except ValueError:
        return None


def info(path: str | Path, evals: str | Path | None = None) -> dict[str, Any]:
    """What a checkpoint records (``psvnet info``), JSON-ready.

    Args:
        path: a checkpoint written by ``psvnet train``.
        evals: folder searched (recursively) for ``metrics.json`` files of ``psvnet evaluate`` that
            scored this checkpoint (besides the checkpoint's own folder); None: only that folder.

    Returns:
        ``file``, ``format``, ``psvnet_version``, ``torch_version``, ``git_rev``, ``saved_at``, ``method``,
        ``method_params``, ``input_size``, ``prior`` ({shape, mean} or None), ``dataset``,
        ``label_fraction``, ``epoch``, ``data``, ``train_config``, ``parameters`` (values in the state dict),
        ``training`` (last training row: loss, train IoU ...; from the checkpoint or the run
        directory's history.csv) and ``evaluations`` (one summary per metrics.json found).
    """
    path = Path(path)
    ckpt = load_checkpoint(path)
    prior = ckpt.get("prior")
    n_weights = sum(int(v.numel()) for v in ckpt["state_dict"].values() if torch.is_tensor(v))
    return {
        "file": str(path),
        **{k: ckpt.get(k) for k in ("format", "psvnet_version", "torch_version", "git_rev", "saved_at", "method",
                                    "method_params", "input_size", "dataset", "label_fraction", "epoch", "data",
                                    "train_config")},
        "prior": None if prior is None else {"shape": list(prior.shape), "mean": float(prior.mean())},
        "parameters": n_weights,
        "training": _last_training_row(ckpt, path.parent),
        "evaluations": _evaluations(path, None if evals is None else Path(evals)),
    }


def format_info(record: dict[str, Any]) -> str:
    """The :func:`info` record as readable lines (the train config and method params in full at the end)."""
    def fmt(v: Any) -> str:
        return "n/a" if v is None else f"{v:.4f}" if isinstance(v, float) else str(v)

    data = record.get("data") or {}
    lines = [
        f"checkpoint {record['file']}",
        f"  method        {record['method']} ({record['parameters']:,} weights and buffers), input "
        f"{record['input_size']}, "
        f"epoch {record['epoch']}",
        f"  trained on    {record['dataset']}, label fraction {fmt(record['label_fraction'])}",
        f"  data          prepared {data.get('prepared', 'unknown')}"
        + (f" <- raw {data['raw_root']}" if data.get("raw_root") else "")
        + (f", frames {data['counts']}" if data.get("counts") else ""),
        "  prior         " + ("none" if record["prior"] is None else
                               f"{record['prior']['shape']} (mean {record['prior']['mean']:.3f})"),
        f"  written by    psvnet {record['psvnet_version']}, torch {fmt(record['torch_version'])}, "
        f"git {record['git_rev']}, at {fmt(record['saved_at'])} (format {record['format']})",
    ]
    training = record.get("training")
    lines.append("  training      " + ("no history" if not training else
                                       ", ".join(f"{k} {fmt(v)}" for k, v in training.items())))
    if not record["evaluations"]:
        lines.append("  evaluations   none found (psvnet evaluate writes metrics.json; pass --evals DIR)")
    for e in record["evaluations"]:
        lines.append(f"  evaluation    {e['test_dataset']}/{e['split']} head {e['head']} ({e['data_source']}, "
                     f"{e['n_images']} images): mIoU {fmt(e['miou'])} +- {fmt(e['miou_std'])}, pooled IoU "
                     f"{fmt(e['pooled_iou'])}, maxF {fmt(e['maxF_perspective'])} (BEV {fmt(e['maxF_bev'])}) "
                     f"[{e['file']}]")
    lines.append(f"  method params {json.dumps(record['method_params'], sort_keys=True)}")
    lines.append(f"  train config  {json.dumps(record['train_config'], sort_keys=True, default=str)}")
    return "\n".join(lines)
