"""Benchmark of one planning step (SEDF + 21 arcs + argmin) at KITTI resolution on one core."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from psvnet.planner.config import PlannerConfig
from psvnet.planner.plan import Goal, make_planner
from psvnet.planner.route import make_world, render
from psvnet.planner.world import RouteConfig


def bench_planner(repeats: int = 50, size: tuple[int, int] = (375, 1242), n_primitives: int = 21,
                  config: PlannerConfig | None = None) -> dict[str, Any]:
    """Time :meth:`Planner.plan` on a rendered frame of the synthetic route (road, obstacles).

    cv2 runs single-threaded during the measurement (restored afterwards).

    Args:
        repeats: timed runs after one warm-up.
        size: mask (H, W) in pixels.
        n_primitives: arcs in the library.
        config: planner parameters (defaults otherwise; ``n_primitives`` overrides).

    Returns:
        ``median_ms``, ``p90_ms``, ``min_ms`` per planning step, ``setup_ms`` (projecting the library,
        once per camera), ``size``, ``n_primitives``, ``repeats``, ``n_feasible``.
    """
    config = replace(config or PlannerConfig(), n_primitives=n_primitives)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        t0 = time.perf_counter()
        planner = make_planner(config, size)
        setup_ms = (time.perf_counter() - t0) * 1e3
        h, w = size
        pixels = np.stack(np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)), -1)
        ground, on_ground = planner.camera.backproject(pixels)
        route = RouteConfig(image_size=size)
        world = make_world(route)
        mask, _ = render(world, np.array([0.0, 0.5 * route.straight_m, 0.0]), ground, on_ground)
        goal = Goal(heading_deg=5.0)
        result = planner.plan(mask, goal)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            planner.plan(mask, goal)
            times.append((time.perf_counter() - t0) * 1e3)
    finally:
        cv2.setNumThreads(threads)
    return {"median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90)),
            "min_ms": float(np.min(times)), "setup_ms": setup_ms, "size": list(size), "n_primitives": n_primitives,
            "repeats": repeats, "n_feasible": int(result.feasible_mask.sum())}
