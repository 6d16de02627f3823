"""Keeping freed memory in the process: the per-frame arrays of a conversion or a robot loop are not
page-faulted in again each frame (**decision**, issue 13)."""

from __future__ import annotations

import ctypes
import ctypes.util

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc mallopt parameters (malloc.h)
_MMAP_THRESHOLD_MAX = 32 << 20  # glibc's largest mmap threshold on 64-bit systems
_NO_TRIM = 2**31 - 1


def keep_freed_memory() -> bool:
    """Make glibc keep freed memory for reuse instead of handing it back to the kernel.

    By default glibc serves an allocation above its adaptive mmap threshold with fresh pages and trims the
    heap top when memory is freed, so every frame's large arrays are page-faulted in again: ~3,000 minor
    faults per converted KITTI + Cityscapes frame pair, ~7,000 and ~20 ms of a 375x1242 -> 192x624 PSV-Net
    frame on a 2-core VM (measured, issue 13's closing note). Fixing the mmap threshold at glibc's maximum
    (32 MiB) and never trimming removes them; the process keeps its peak heap (the resident size it reached
    anyway). Process-wide; ``psvdata convert`` (its workers, or the process itself with ``--jobs 1``) and a
    CPU :class:`psvnet.api.Predictor` call it. Returns whether the C library took both settings (False off
    glibc, where it does nothing).
    """
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)) and bool(mallopt(_M_TRIM_THRESHOLD, _NO_TRIM))
