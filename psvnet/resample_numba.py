"""The measured-normals resize of :func:`psvnet.resample.resize_normals_batch` as one numba pass, for CPU batches.

:class:`psvnet.api.Predictor` (the robot loop) resizes every SNE frame to the network input size. The torch
version makes ~10 full-resolution temporaries (the measured mask, the 4-channel stack, one gather and one
product per tap); this kernel reads each input normal once, pools rows then columns with the same
float32 taps (:func:`psvnet.resample.area_taps`) in the same order, and applies the same rule (a cell
with less than ``min_share`` measured area, or a zero mean, is the sentinel (0, 0, -1)), so it equals the
torch version to float32 round-off and the numpy one used for the training frames to 1e-5 (tested).
Large outputs are split by rows between ``torch.get_num_threads()`` threads (the kernel releases the GIL).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numba
import numpy as np
import torch

from psvnet.resample import MIN_MEASURED_SHARE, MISSING_NORMAL, area_taps

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
# torch compares float32 tensors with Python scalars in float32: the same thresholds here
_MEASURED_EPS = np.float32(1e-3)
_NORM_EPS = np.float32(1e-6)
_ONE = np.float32(1.0)
# output pixels a thread: 375x1242 -> 192x624 takes 0.8 ms on one thread, 1.0 ms on two (the pool's start);
# -> 384x1248 2.4 ms on one, 1.5 ms on two (script, 2-core VM)
_MIN_PIXELS_PER_THREAD = 1 << 17


@numba.njit("void(f4[:, :, ::1], i8[:, ::1], f4[:, ::1], i8[:, ::1], f4[:, ::1], f4, i8, i8, f4[:, :, ::1])", **_JIT)
def resize_rows(normals, row_index, row_weight, col_index, col_weight, min_share, i0, i1, out):
    """Output rows ``i0 .. i1-1`` of one frame.

    Args:
        normals: (3, H, W) float32 SNE normals.
        row_index, row_weight: (h, kr) taps of each output row (:func:`psvnet.resample.area_taps`).
        col_index, col_weight: (w, kc) taps of each output column.
        min_share: least measured area share of a valid cell.
        i0, i1: the output rows to write.
        out: (3, h, w) float32, written in place.
    """
    width = normals.shape[2]
    pooled = np.empty((4, width), np.float32)  # rows pooled: x, y, z of the measured normals, measured share
    for i in range(i0, i1):
        pooled[:] = 0.0
        for t in range(row_index.shape[1]):
            wt = row_weight[i, t]
            if wt == 0.0:  # padding tap
                continue
            r = row_index[i, t]
            for x in range(width):
                n0, n1, n2 = normals[0, r, x], normals[1, r, x], normals[2, r, x]
                if max(abs(n0), abs(n1), abs(n2 + _ONE)) > _MEASURED_EPS:  # not the missing-depth sentinel (0, 0, -1)
                    pooled[0, x] += n0 * wt
                    pooled[1, x] += n1 * wt
                    pooled[2, x] += n2 * wt
                    pooled[3, x] += wt
        for j in range(col_index.shape[0]):
            m0 = np.float32(0.0)
            m1 = np.float32(0.0)
            m2 = np.float32(0.0)
            share = np.float32(0.0)
            for t in range(col_index.shape[1]):
                wt = col_weight[j, t]
                c = col_index[j, t]
                m0 += pooled[0, c] * wt
                m1 += pooled[1, c] * wt
                m2 += pooled[2, c] * wt
                share += pooled[3, c] * wt
            norm = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            if share >= min_share and norm > _NORM_EPS:
                out[0, i, j] = m0 / norm
                out[1, i, j] = m1 / norm
                out[2, i, j] = m2 / norm
            else:
                out[0, i, j] = MISSING_NORMAL[0]
                out[1, i, j] = MISSING_NORMAL[1]
                out[2, i, j] = MISSING_NORMAL[2]


@lru_cache(maxsize=16)
def _taps(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    index, weight = area_taps(n_in, n_out)
    return np.ascontiguousarray(index), np.ascontiguousarray(weight)


def resize_normals_cpu(normals: torch.Tensor, size: tuple[int, int],
                       min_share: float = MIN_MEASURED_SHARE) -> torch.Tensor:
    """:func:`psvnet.resample.resize_normals_batch` on CPU tensors: (B, 3, H, W) -> (B, 3, h, w) float32."""
    if normals.ndim != 4 or normals.shape[1] != 3:
        raise ValueError(f"resize_normals_cpu: expected (B, 3, H, W) normals, got shape {tuple(normals.shape)}")
    if normals.device.type != "cpu":
        raise ValueError(f"resize_normals_cpu: expected a CPU tensor, got one on {normals.device}")
    x = normals.float().contiguous().numpy()
    b, _, height, width = x.shape
    h, w = size
    row_index, row_weight = _taps(height, h)
    col_index, col_weight = _taps(width, w)
    out = np.empty((b, 3, h, w), np.float32)
    threads = max(1, min(torch.get_num_threads(), h * w // _MIN_PIXELS_PER_THREAD, h))
    step = -(-h // threads)
    tasks = [(i, i0, min(h, i0 + step)) for i in range(b) for i0 in range(0, h, step)]

    def run(task: tuple[int, int, int]) -> None:
        i, i0, i1 = task
        resize_rows(x[i], row_index, row_weight, col_index, col_weight, np.float32(min_share), i0, i1, out[i])

    if threads == 1 or len(tasks) == 1:
        for task in tasks:
            run(task)
    else:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            list(pool.map(run, tasks))
    return torch.from_numpy(out)
