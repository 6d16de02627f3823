"""One camera view of a scene: RGB, exact Z-depth, exact normals (camera axes) and the material map,
all from the same ray-cast hits; plus the common frame loop (per-frame seeds, ``--jobs``, progress)
and the truth folder writer shared by the four dataset generators.

Truth folder layout (never read by the converters)::

    <truth>/truth.json                          dataset, config used, layout description, frame list
    <truth>/<split>/<group>/<stem>_depth.npy    float32 (H, W) exact Z-depth in metres, 0 = sky / no surface
    <truth>/<split>/<group>/<stem>_normals.npy  float32 (3, H, W) exact unit normals, camera axes (x right,
                                                y down, z forward), facing the camera (the ground is about
                                                (0, -1, 0)); (0, 0, 0) where there is no surface
    <truth>/<split>/<group>/<stem>_label.png    uint8 1 navigable / 0 not / 255 not evaluated

``<group>`` mirrors the raw tree (Cityscapes city, ORFD or INDOOR sequence; empty for KITTI).
"""

from __future__ import annotations

import os
import time
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from psvdata.io import write_npy, write_png
from psvdata.synth.camera import Pinhole
from psvdata.synth.raycast import Hits, Scene
from psvdata.synth.shading import MATERIAL_ID, MATERIALS, shade, shadow_mask

TRUTH_LAYOUT = ("<split>/<group>/<stem>_depth.npy float32 (H,W) Z-depth m (0 none); _normals.npy float32 (3,H,W) "
                "camera axes x right y down z forward, facing the camera, 0 none; _label.png uint8 1/0/255")


@dataclass
class View:
    """A rendered camera view.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 Z-depth in metres, 0 where no surface.
        normals: (3, H, W) float32 unit normals in camera axes facing the camera, 0 where no surface.
        material: (H, W) int32 material id, -1 where no surface (sky).
        hits: the raw hits (world frame).
    """

    rgb: np.ndarray
    depth: np.ndarray
    normals: np.ndarray
    material: np.ndarray
    hits: Hits


def render_view(scene: Scene, cam: Pinhole, rng: np.random.Generator, *, shadows: bool = True,
                haze_m: float = 350.0, max_depth_m: float = 400.0, noise: float = 0.012) -> View:
    """Ray-cast and shade one camera view of ``scene`` (the sun is ``scene.meta["sun"]``)."""
    origin = cam.centre
    dirs = cam.rays()
    hits = scene.cast(origin, dirs, t_max=max_depth_m)
    h, w = cam.height, cam.width
    sun = scene.meta["sun"]
    idx = np.flatnonzero(hits.hit)
    points = origin + hits.t[idx, None] * dirs[idx]
    lit = None
    if shadows:
        lit = np.ones(hits.t.size)
        lit[idx] = shadow_mask(scene, points, sun)
    tex_seed = int(rng.integers(0, 2**31 - 1))
    rgb = shade(scene, hits, origin, dirs, w, h, rng, sun=sun, haze_m=haze_m, clouds=scene.meta.get("clouds", 0.4),
                seed=tex_seed, lit=lit, noise=noise, points=points)
    depth = np.where(hits.hit, hits.t, 0.0).astype(np.float32).reshape(h, w)
    normals = cam.to_camera(hits.normal).astype(np.float32).T.reshape(3, h, w)
    return View(rgb, depth, normals, hits.material.reshape(h, w), hits)


def label_from_materials(material: np.ndarray, table: dict[str, int], default: int, sky: int) -> np.ndarray:
    """(H, W) uint8 map ``table[material name]`` (``default`` for unlisted materials, ``sky`` where no hit)."""
    lut = np.full(len(MATERIALS) + 1, default, np.uint8)
    for name, value in table.items():
        lut[MATERIAL_ID[name]] = value
    lut[-1] = sky  # material -1 (no hit) indexes the last entry
    return lut[material]


def saved_config(cfg: Any) -> dict[str, Any]:
    """The config as saved beside the outputs, without ``jobs`` (which cannot change the output)."""
    from psvdata.config import to_dict

    return {k: v for k, v in to_dict(cfg).items() if k != "jobs"}


def frame_rng(seed: int, dataset: str, frame_key: str) -> np.random.Generator:
    """The generator of one frame: a function of (seed, dataset, frame key) only, so ``--jobs`` cannot
    change the output."""
    return np.random.default_rng([int(seed), zlib.crc32(f"{dataset}/{frame_key}".encode())])


def write_truth(truth: Path, rel_stem: str, view: View, label: np.ndarray | None) -> None:
    """Write one frame's exact depth, normals and label under ``truth`` (layout: module docstring)."""
    write_npy(truth / f"{rel_stem}_depth.npy", view.depth)
    write_npy(truth / f"{rel_stem}_normals.npy", view.normals)
    if label is not None:
        write_png(truth / f"{rel_stem}_label.png", label)


@dataclass(frozen=True)
class Summary:
    """What a generator run wrote."""

    dataset: str
    frames: int
    out: Path
    truth: Path | None
    seconds: float

    def line(self) -> str:
        """One-line summary for the CLI."""
        where = f"{self.out}" + (f" (truth {self.truth})" if self.truth else "")
        rate = self.frames / self.seconds if self.seconds > 0 else float("inf")
        return f"synth {self.dataset}: {self.frames} frames -> {where} in {self.seconds:.1f} s ({rate:.2f} frames/s)"


def run_frames(dataset: str, tasks: Sequence[Any], worker: Callable[[Any], Any], jobs: int,
               progress: bool = True) -> list[Any]:
    """Run ``worker(task)`` for every task, in ``jobs`` processes, with a progress bar; results in task order."""
    jobs = max(1, min(int(jobs), len(tasks) or 1, os.cpu_count() or 1))
    bar = tqdm(total=len(tasks), desc=f"synth {dataset}", unit="frame", disable=not progress)
    results = []
    try:
        if jobs == 1:
            for task in tasks:
                results.append(worker(task))
                bar.update()
        else:
            # forkserver, not plain fork: the parent may already run torch / BLAS threads.
            ctx = get_context("forkserver")
            ctx.set_forkserver_preload([worker.__module__])
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                for result in pool.map(worker, tasks):
                    results.append(result)
                    bar.update()
    finally:
        bar.close()
    return results


def timer() -> Callable[[], float]:
    """A stopwatch: call the result to get the seconds elapsed."""
    start = time.perf_counter()
    return lambda: time.perf_counter() - start
