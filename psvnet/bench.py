"""``psvnet bench``: renderer, inference and training-step timings (medians of repeats, not a test).

* Renderer forward + backward at 384x1248 with 30 + 3 vertices: the banded renderer in polygon and
  triangle mode against the naive all-edges version, measured in the same run (ratios reported).
* Inference frames per second (batch 1) at 192x624 and 384x1248 of PSV-Net's E2 (``predict`` runs
  only E2 and renders the hard mask), SNE-RoadSeg and OFF-Net through ``Method.predict``, timed
  round-robin in one run (demo-profile variants, or the paper's with ``variants=PAPER_VARIANTS``).
* One planning step of the visual planner (21 primitives at 375x1242).
* PSV-Net's E2 (batch 1) in PyTorch and in onnxruntime (the graph of ``psvnet export onnx``) at the
  inference sizes, timed round-robin, with the max vertex difference between the two.
* One training step (forward, backward, optimiser step) of Net-I, of Net-II and of each other
  method at the demo input size and batch.
* With ``end_to_end``: frames per second of :class:`psvnet.api.Predictor` (the whole inference path) from a raw KITTI
  ``depth_u16`` frame to the mask at label size (:func:`bench_end_to_end`).

Methods are built with random weights (speed does not depend on them) from their demo-profile
Config, or from ``params`` (e.g. the paper profile) when given.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from psvdata.bench import median_time
from psvnet.methods import METHODS, build_method
from psvnet.render import auxiliary_points, close_region, render_polygon_naive, render_region

PAPER_PSV = {"vertices": 30, "net1_base": 16, "net1_levels": 4, "net2_base": 16, "gcn_hidden": 192, "gcn_blocks": 6}
DEMO_VARIANTS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("psv", "PSV-Net E2 (demo profile)", {}),
    ("sne", "SNE-RoadSeg-18", {"depth": 18}),
    ("off", "OFF-Net-b0", {"variant": "b0"}),
)
PAPER_VARIANTS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("psv", "PSV-Net E2 (paper profile)", PAPER_PSV),
    ("sne", "SNE-RoadSeg-152", {"depth": 152}),
    ("off", "OFF-Net-b2", {"variant": "b2"}),
)


@dataclass(frozen=True)
class BenchConfig:
    """What to time.

    Attributes:
        render_size: (H, W) of the renderer benchmark; vertices: polyline vertices (+ ``n_aux``).
        sizes: inference sizes (H, W).
        train_size, train_batch: size and batch of the training-step benchmark.
        repeats, warmup: timed and untimed repetitions.
        threads: torch threads (the 2 CPU cores of the reference machine).
        methods: registry names of the training-step benchmark (default all registered).
        params: per-method parameter overrides of the training-step benchmark (e.g. the paper profile).
        variants: (registry name, label, method params) triples of the inference benchmark
            (``DEMO_VARIANTS``, ``PAPER_VARIANTS``).
        naive: also time the naive all-edges renderer.
        planner: also time one planning step (21 primitives at 375x1242, ``psvnet.planner``).
        onnx: also time E2 in onnxruntime beside PyTorch (:func:`bench_onnx`).
        end_to_end: also time raw depth -> SNE -> E2 -> mask at label size (:func:`bench_end_to_end`).
        real_root: folder of the real sample files for ``end_to_end`` (None: ``../shared/data/real``).
    """

    render_size: tuple[int, int] = (384, 1248)
    vertices: int = 30
    n_aux: int = 3
    sizes: tuple[tuple[int, int], ...] = ((192, 624), (384, 1248))
    train_size: tuple[int, int] = (96, 320)
    train_batch: int = 4
    repeats: int = 5
    warmup: int = 1
    threads: int = 2
    methods: tuple[str, ...] = tuple(METHODS)
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    variants: tuple[tuple[str, str, dict[str, Any]], ...] = DEMO_VARIANTS
    naive: bool = True
    planner: bool = True
    onnx: bool = True
    end_to_end: bool = False
    real_root: str | None = None


def _polyline(size: tuple[int, int], n: int, seed: int = 0) -> torch.Tensor:
    h, w = size
    g = torch.Generator().manual_seed(seed)
    xs = torch.linspace(-0.5, w - 0.5, n)
    ys = h * 0.45 + h * 0.08 * torch.randn(n, generator=g)
    return torch.stack([xs, ys], 1)[None]


def bench_renderer(config: BenchConfig) -> dict[str, Any]:
    """Forward + backward seconds of the renderer modes (and the naive version) with their ratios."""
    size = config.render_size
    base = _polyline(size, config.vertices)
    out: dict[str, Any] = {"size": list(size), "vertices": config.vertices, "aux": config.n_aux}

    def step(mode: str) -> Callable[[], None]:
        def run() -> None:
            v = base.clone().requires_grad_()
            render_region(v, size, mode=mode, n_aux=config.n_aux).sum().backward()  # type: ignore[arg-type]
        return run

    out["polygon_s"] = median_time(step("polygon"), config.repeats, config.warmup)
    out["triangles_s"] = median_time(step("triangles"), config.repeats, config.warmup)
    if config.naive:
        def naive() -> None:
            v = base.clone().requires_grad_()
            render_polygon_naive(close_region(v, auxiliary_points(size, config.n_aux)), size).sum().backward()
        out["naive_s"] = median_time(naive, max(1, config.repeats // 2), 0)
        out["naive_over_polygon"] = out["naive_s"] / out["polygon_s"]
        out["naive_over_triangles"] = out["naive_s"] / out["triangles_s"]
    return out


def _prior(size: tuple[int, int]) -> np.ndarray:
    h, w = size
    rows, cols = np.mgrid[0:h, 0:w]
    inside = (rows > 0.45 * h) & (np.abs(cols - w / 2) < (rows - 0.45 * h) / (0.55 * h) * 0.45 * w + 0.05 * w)
    return np.where(inside, 0.8, 0.1).astype(np.float32)


def _batch(size: tuple[int, int], b: int) -> dict[str, torch.Tensor]:
    h, w = size
    g = torch.Generator().manual_seed(0)
    normals = torch.nn.functional.normalize(torch.randn(b, 3, h, w, generator=g), dim=1)
    label = (torch.rand(b, h, w, generator=g) > 0.5).long()
    return {"normals": normals, "rgb": torch.rand(b, 3, h, w, generator=g), "label": label,
            "has_label": torch.ones(b, dtype=torch.bool), "index": torch.arange(b)}


def _build(name: str, config: BenchConfig, size: tuple[int, int]) -> Any:
    return build_method(name, dict(config.params.get(name, {})), size, _prior(size))


def bench_inference(config: BenchConfig) -> list[dict[str, Any]]:
    """Frames per second of ``Method.predict`` (batch 1, as the paper) per variant and size.

    PSV-Net's ``predict`` runs only E2 (IFE + GCN, mask rendered), the baselines their whole network
    plus the softmax. At each size all variants are built first and the timed calls go round-robin
    (one call of each per round), so a change in machine load affects every method alike.

    Returns:
        One row per (variant, size): ``method``, ``label``, ``size`` "HxW", ``params_m`` (millions,
        the whole method: PSV-Net's count includes Net-I, which does not run at inference),
        ``median_s``, ``fps``; a variant that does not build gets ``error`` instead.
    """
    rows: list[dict[str, Any]] = []
    rounds = config.warmup + config.repeats
    for h, w in config.sizes:
        batch = _batch((h, w), 1)
        built: list[tuple[dict[str, Any], Any]] = []
        for name, label, params in config.variants:
            row: dict[str, Any] = {"method": name, "label": label, "size": f"{h}x{w}"}
            torch.manual_seed(0)
            try:
                method = build_method(name, dict(params), (h, w), _prior((h, w))).eval()
            except ImportError as exc:  # a method whose module is missing is reported, not fatal
                rows.append({**row, "error": f"not available ({exc})"})
                continue
            row["params_m"] = sum(p.numel() for p in method.parameters()) / 1e6
            built.append((row, method))
        times: list[list[float]] = [[] for _ in built]
        with torch.inference_mode():
            for r in range(rounds):
                for (_, method), record in zip(built, times, strict=True):
                    start = time.perf_counter()
                    method.predict(batch)
                    if r >= config.warmup:
                        record.append(time.perf_counter() - start)
        for (row, _), record in zip(built, times, strict=True):
            median = statistics.median(record)
            rows.append({**row, "median_s": median, "fps": 1.0 / median})
    return rows


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """Inference rows as a Markdown table (frames per second per variant and size)."""
    sizes = list(dict.fromkeys(r["size"] for r in rows))
    labels = list(dict.fromkeys(r["label"] for r in rows))
    params = {r["label"]: r["params_m"] for r in rows if "params_m" in r}
    cell = {(r["label"], r["size"]): ("n/a" if "error" in r else f"{r['fps']:.2f}") for r in rows}
    lines = ["| method | parameters (M) | " + " | ".join(f"fps at {s}" for s in sizes) + " |",
             "|---|---|" + "---|" * len(sizes)]
    for label in labels:
        n = f"{params[label]:.1f}" if label in params else "n/a"
        lines.append(f"| {label} | {n} | " + " | ".join(cell.get((label, s), "n/a") for s in sizes) + " |")
    return "\n".join(lines)


def bench_train_steps(config: BenchConfig) -> dict[str, Any]:
    """Seconds of one training step (forward, backward, optimiser steps) per network."""
    size, out = config.train_size, {}
    batch = _batch(size, config.train_batch)
    for name in config.methods:
        try:
            method = _build(name, config, size).train()
        except Exception as exc:
            out[name] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        optimizers = method.make_optimizers()
        phases = [("net1", 0), ("net2", 10 ** 6 - 1)] if name == "psv" else [(name, 0)]
        for label, epoch in phases:
            def step(m=method, e=epoch, opts=optimizers) -> None:
                losses = m(batch, e)
                for o in opts:
                    o.zero_grad(set_to_none=True)
                losses["loss"].backward()
                for o in opts:
                    o.step()
            method.on_epoch_start(epoch, 10 ** 6)  # the last of 10^6 epochs: Net-I frozen
            key = f"{name}:{label}" if name == "psv" else name
            out[key] = {"seconds": median_time(step, config.repeats, config.warmup), "size": list(size),
                        "batch": config.train_batch}
    if "psv:net1" in out and "psv:net2" in out:
        out["psv:net1"]["note"] = "Net-I and Net-II together (epochs before the freeze)"
        out["psv:net2"]["note"] = "Net-II alone (Net-I frozen, pseudo label by one encoder pass)"
    return out


def bench_onnx(config: BenchConfig) -> list[dict[str, Any]]:
    """Frames per second of PSV-Net's E2 (batch 1, no rendering) in PyTorch and in onnxruntime.

    For every ``psv`` variant and size, E2 is exported (:func:`psvnet.export.onnx.save_e2`, into a
    temporary folder) and both runtimes are timed round-robin on one seeded normals image, onnxruntime
    with ``config.threads`` intra-op threads like torch.

    Returns:
        One row per (variant, size): ``label``, ``size`` "HxW", ``torch_fps``, ``onnxruntime_fps``,
        ``max_error_px`` (max |onnxruntime - PyTorch| over the vertex coordinates, pixels), ``onnxruntime``
        (its version).
    """
    import tempfile
    from functools import partial

    import onnxruntime

    from psvnet.export.onnx import onnx_session, run_onnx, save_e2

    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as folder:
        for name, label, params in config.variants:
            if name != "psv":
                continue
            for h, w in config.sizes:
                torch.manual_seed(0)
                method = build_method(name, dict(params), (h, w), _prior((h, w))).eval()
                path = f"{folder}/e2_{h}x{w}.onnx"
                graph, _ = save_e2(method, path)
                session = onnx_session(path, config.threads)
                image = _batch((h, w), 1)["normals"]
                runs = {"torch": partial(graph, image), "onnxruntime": partial(run_onnx, session, image.numpy())}
                times: dict[str, list[float]] = {k: [] for k in runs}
                with torch.inference_mode():
                    for r in range(config.warmup + config.repeats):
                        for key, run in runs.items():
                            start = time.perf_counter()
                            run()
                            if r >= config.warmup:
                                times[key].append(time.perf_counter() - start)
                    error = float(np.abs(run_onnx(session, image.numpy()) - graph(image).numpy()).max())
                rows.append({"label": label, "size": f"{h}x{w}", "torch_fps": 1.0 / statistics.median(times["torch"]),
                             "onnxruntime_fps": 1.0 / statistics.median(times["onnxruntime"]),
                             "max_error_px": error, "onnxruntime": onnxruntime.__version__})
    return rows


def bench_end_to_end(config: BenchConfig) -> list[dict[str, Any]]:
    """Frames per second of PSV-Net inference from a raw depth frame to the mask at label size (batch 1).

    One frame through :class:`psvnet.api.Predictor` (the robot-loop API, ``psvnet predict``'s path): the
    KITTI ``depth_u16`` frame (uint16 millimetres, in memory, as a driver hands it over; the real
    um_000000, else a synthetic road) -> metres -> SNE normals at full resolution with the KITTI horizon
    mask -> resized to the input size as the training frames are -> E2 (the polyline) -> the polyline
    rendered as the hard mask at the label size. E2 runs in PyTorch and, in a second predictor, in
    onnxruntime (``engine="onnxruntime"``). Runs round-robin over the ``psv`` variants, both engines and
    every size, so load changes hit all alike; each round also times the two halves of the path on their own.

    Returns:
        One row per (variant, engine, size): ``label``, ``engine``, ``size`` "HxW", ``label_size`` "HxW",
        ``input`` (which frame), ``median_s``, ``fps`` (of the whole path), ``stages_ms`` (medians: ``sne`` = metres +
        :meth:`~psvnet.api.Predictor.normals`, ``network`` = resize + E2 + render,
        :meth:`~psvnet.api.Predictor.predict_normals`).
    """
    from psvdata.bench import kitti_depth_frame
    from psvnet.api import Predictor

    raw, K, source = kitti_depth_frame(None if config.real_root is None else Path(config.real_root))
    normals = None

    def whole(predictor: Predictor) -> None:
        predictor(raw.astype(np.float32) / 1000.0, K)

    def sne(predictor: Predictor) -> None:
        nonlocal normals
        normals = predictor.normals(torch.from_numpy(raw.astype(np.float32) / 1000.0)[None, None], K)

    def network(predictor: Predictor) -> None:
        predictor.predict_normals(normals)

    built = []
    for name, label, params in config.variants:
        if name != "psv":
            continue
        for h, w in config.sizes:
            torch.manual_seed(0)
            method = build_method(name, dict(params), (h, w), _prior((h, w)))
            for engine in ("torch", "onnxruntime"):
                built.append((label, engine, (h, w), Predictor(method, "cpu", horizon_mask=True, engine=engine),
                              {"total": [], "sne": [], "network": []}))
    with torch.inference_mode():
        for r in range(config.warmup + config.repeats):
            for _, _, _, predictor, times in built:
                for key, fn in (("total", whole), ("sne", sne), ("network", network)):
                    start = time.perf_counter()
                    fn(predictor)
                    if r >= config.warmup:
                        times[key].append(time.perf_counter() - start)
    rows = []
    for label, engine, (h, w), _, times in built:
        median = statistics.median(times["total"])
        rows.append({"label": label, "engine": engine, "size": f"{h}x{w}",
                     "label_size": f"{raw.shape[0]}x{raw.shape[1]}", "input": source, "median_s": median,
                     "fps": 1.0 / median,
                     "stages_ms": {k: 1000.0 * statistics.median(times[k]) for k in ("sne", "network")}})
    return rows


def bench(config: BenchConfig) -> dict[str, Any]:
    """All three benchmarks; returns a JSON-ready dict."""
    threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        result = {"threads": config.threads, "torch": torch.__version__, "renderer": bench_renderer(config),
                  "inference": bench_inference(config), "train_step": bench_train_steps(config)}
        if config.planner:
            from psvnet.planner.bench import bench_planner

            result["planner"] = bench_planner(repeats=max(20, 10 * config.repeats))
        if config.onnx:
            result["onnx"] = bench_onnx(config)
        if config.end_to_end:
            result["end_to_end"] = bench_end_to_end(config)
        return result
    finally:
        torch.set_num_threads(threads)
