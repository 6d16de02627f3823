"""File I/O shared by readers, converters and the generator: checked reads, atomic writes.

Every write goes to a temporary name in the destination folder and is then renamed, so an
interrupted run never leaves a half-written file that a rerun would trust.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from psvdata.errors import DataError


@contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds."""
    path = Path(path)
    ensure_dir(path.parent)
    try:
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.name}.", suffix=suffix if suffix is not None else path.suffix + ".tmp",
            dir=path.parent,
        )
    except OSError as exc:
        raise DataError(path.parent, "a folder this user can write to", exc.strerror or str(exc),
                        "check the folder's permissions or choose another output") from exc
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp creates 0600; outputs get the usual permissions
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def ensure_dir(path: str | Path) -> Path:
    """Create the folder ``path`` (and parents); DataError when it is a file, under a file or not creatable."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        blocker = next((p for p in (path, *path.parents) if p.exists() and not p.is_dir()), None)
        found = f"{blocker} is a file" if blocker is not None else exc.strerror or str(exc)
        raise DataError(path, "a folder (or a path where one can be created)", found,
                        "choose an output folder that is not a file or inside one, and that you may write") from exc
    return path


def missing_reason(path: str | Path) -> str:
    """Why ``path`` is not a readable regular file: ``no such file``, ``a directory``, ``a symlink loop``..."""
    path = Path(path)
    if path.is_symlink():
        try:
            path.resolve(strict=True)
        except RuntimeError:
            return "a symlink loop"
        except OSError:
            return f"a broken symbolic link (to {os.readlink(path)})"
    if path.is_dir():
        return "a directory"
    if path.exists():
        return "not a regular file"
    return "no such file"


def read_bytes(path: str | Path, expected: str) -> bytes:
    """The bytes of the regular file ``path``; DataError (naming ``expected``) when it is missing, a directory,
    a symlink loop, or unreadable (permission denied, I/O error)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, expected, missing_reason(path))
    try:
        return path.read_bytes()
    except OSError as exc:
        raise DataError(path, f"{expected} this user can read", exc.strerror or str(exc),
                        "check the file's permissions") from exc


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes(path: str | Path, data: bytes) -> None:
    """Atomically write raw bytes."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | Path, text: str) -> None:
    """Atomically write UTF-8 text."""
    write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any) -> None:
    """Atomically write ``obj`` as indented JSON."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def write_png(path: str | Path, image: np.ndarray, *, rgb: bool = True) -> None:
    """Atomically write a PNG.

    Args:
        image: (H, W) uint8/uint16, or (H, W, 3) uint8/uint16 in RGB order when ``rgb``.
    """
    if image.dtype not in (np.uint8, np.uint16):
        raise TypeError(f"write_png: expected uint8 or uint16, got {image.dtype} for {path}")
    if image.ndim == 3 and rgb:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    write_bytes(path, buf.tobytes())


def write_npy(path: str | Path, array: np.ndarray) -> None:
    """Atomically write a ``.npy`` array (lossless)."""
    with atomic_path(path, suffix=".npy.tmp") as tmp:
        with open(tmp, "wb") as f:
            np.save(f, array)


def read_png(path: str | Path, *, mode: str = "rgb") -> np.ndarray:
    """Read a PNG with a clear error on a missing, corrupt or truncated file.

    Args:
        mode: ``"rgb"`` -> (H, W, 3) uint8 RGB; ``"gray"`` -> (H, W) uint8;
            ``"unchanged"`` -> as stored (16-bit kept: never use the default cv2 flag for depth).
    """
    path = Path(path)
    data = np.frombuffer(read_bytes(path, "an existing PNG file"), dtype=np.uint8)
    flags = {"rgb": cv2.IMREAD_COLOR, "gray": cv2.IMREAD_GRAYSCALE, "unchanged": cv2.IMREAD_UNCHANGED}
    if mode not in flags:
        raise ValueError(f"read_png: mode must be one of {sorted(flags)}, got {mode!r}")
    image = cv2.imdecode(data, flags[mode]) if data.size else None
    if image is None or not _png_complete(data):
        raise DataError(path, "a readable PNG image", f"{data.size} bytes that do not decode as a complete PNG",
                        "the file is corrupt or truncated; re-extract it from the dataset archive")
    if mode == "rgb":
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


def _png_complete(data: np.ndarray) -> bool:
    """True when a PNG byte stream ends with its IEND chunk (cv2 silently decodes truncated files)."""
    return data.size >= 12 and data[-8:-4].tobytes() == b"IEND"


def read_png_u16(path: str | Path) -> np.ndarray:
    """Read a single-channel 16-bit PNG as (H, W) uint16; error if it is not 16-bit."""
    image = read_png(path, mode="unchanged")
    if image.dtype != np.uint16 or image.ndim != 2:
        raise DataError(path, "a single-channel 16-bit PNG", f"{image.ndim}-D {image.dtype} with shape {image.shape}")
    return image


def read_json(path: str | Path) -> Any:
    """Read JSON with a clear error naming the file."""
    path = Path(path)
    data = read_bytes(path, "an existing JSON file")
    try:
        return json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(path, "valid JSON", f"a parse error ({exc})") from exc
