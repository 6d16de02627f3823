"""Benchmark of the generator: one full-size KITTI frame with its scan (issue 3 item 8: <= 1 s a core).

Run ``OMP_NUM_THREADS=1 python -m psvdata.synth.bench`` (or call :func:`bench_kitti_frame`); the lead
wires it into ``psvdata bench``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from psvdata.synth.kitti import KittiSynthConfig, make_kitti_frame, write_kitti_frame


def bench_kitti_frame(repeats: int = 7, width: int = 1242, height: int = 375, write: bool = True) -> dict[str, float]:
    """Render (and write) ``repeats`` different KITTI frames; medians of wall and CPU seconds per frame.

    The first frame is a warm-up and is not counted. CPU seconds are those of this process (all its
    threads), the honest measure of one core's work on a shared machine.
    """
    cfg = KittiSynthConfig(width=width, height=height)
    wall, cpu = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats + 1):
            t0, c0 = time.perf_counter(), time.process_time()
            frame = make_kitti_frame(cfg, "training", ("um", "umm", "uu")[i % 3], i)
            if write:
                write_kitti_frame(frame, Path(tmp), None, "training")
            if i:
                wall.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
    return {"frames": float(repeats), "median_wall_s": float(np.median(wall)), "median_cpu_s": float(np.median(cpu)),
            "min_wall_s": float(np.min(wall))}


def main() -> None:
    """Print the benchmark as one line."""
    r = bench_kitti_frame()
    print(f"synth kitti 1242x375 frame + 64-beam scan + write: median {r['median_wall_s']:.3f} s wall, "
          f"{r['median_cpu_s']:.3f} s CPU (min {r['min_wall_s']:.3f} s, {int(r['frames'])} frames)")


if __name__ == "__main__":
    main()
