"""Checkpoints: weights plus everything needed to rebuild the method and resume training.

A checkpoint is a ``torch.save`` dict with keys:
    ``format`` (int), ``psvnet_version``, ``git_rev``, ``method`` (registry name), ``method_params``
    (dict for the method's Config), ``input_size`` [H, W], ``prior`` ((H, W) float32 ndarray or
    None), ``train_config`` (resolved dict), ``dataset``, ``label_fraction``, ``epoch`` (epochs
    completed), ``state_dict``, ``optimizers`` / ``schedulers`` (lists of state dicts), ``rng``.
Writes are atomic.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import torch

from psvdata.errors import DataError
from psvdata.io import atomic_path
from psvnet import __version__
from psvnet.methods import build_method
from psvnet.methods.base import Method

FORMAT = 1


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


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """Atomically save a checkpoint dict (see module docstring); adds format, version, git rev."""
    payload = {"format": FORMAT, "psvnet_version": __version__, "git_rev": git_revision(), **payload}
    with atomic_path(path, suffix=".pt.tmp") as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint dict with a clear error for a missing or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "a psvnet checkpoint (.pt) written by `psvnet train`", "no such file")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # torch raises many types for foreign or truncated files
        raise DataError(path, "a psvnet checkpoint (.pt)", f"a file torch cannot load ({exc})") from exc
    if not isinstance(ckpt, dict) or "method" not in ckpt or ckpt.get("format") != FORMAT:
        found = f"format {ckpt.get('format')!r}" if isinstance(ckpt, dict) else type(ckpt).__name__
        raise DataError(path, f"a psvnet checkpoint of format {FORMAT}", found)
    return ckpt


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
