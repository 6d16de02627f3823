"""``psvdata bench``: time the geometry hot paths on this machine, against naive baselines.

Measured (median of ``repeats`` runs each; a baseline is called alternately with ours, after one
warm-up call of each, so that a change in machine load hits both alike):

- ``sne_1242x375`` / ``sne_1280x720`` / ``sne_2048x1024``: :func:`psvdata.geometry.sne_normals` on a
  KITTI ``depth_u16`` frame, an ORFD ``dense_depth`` frame (synthetic road scenes of those sizes without
  the real files) and a synthetic road with Cityscapes intrinsics. Baseline: a direct port of the
  published estimator (``F.conv2d`` for every difference), whose normals ours equal to float32 round-off.
- ``projection``: :func:`psvdata.geometry.lidar_to_depth` of a real HDL-64E scan (a synthetic 120k-point
  scan without the real files). Baseline: a per-point loop, timed on a subset and scaled to the scan.
- ``densify_linear`` / ``densify_nearest``: :func:`psvdata.geometry.densify_depth` of that sparse map.
  Baseline for linear: ``scipy.interpolate.LinearNDInterpolator`` (Qhull's triangulation) evaluated on the
  whole image.
- ``kitti_frame`` / ``cityscapes_frame``: one frame as the conversion reads, computes and writes it, on
  one core (KITTI: scan -> project -> linear densify -> SNE; Cityscapes 2048x1024: disparity -> depth ->
  SNE; each writes the depth PNG and the normals).
- ``synth_kitti_frame``: ``psvdata synth kitti`` rendering and writing one frame.
- ``convert_kitti_jobs2``: ``psvdata convert kitti`` of a synthetic tree with 2 worker processes, in ms
  per frame; baseline: the same with ``--jobs 1`` (the speed-up is the throughput scaling).

The process keeps freed memory (:func:`psvdata.memory.keep_freed_memory`), as the conversion's processes
do, so neither ours nor a baseline pays page faults for the arrays the previous call freed.

Longer than 350 lines on purpose: one timing table whose rows, their inputs and their naive baselines
belong together (each is a short function); split, the table would be read across files.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from psvdata.errors import ConfigError

DEFAULT_REAL_ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
SYNTHETIC_POINTS = 120_000
TARGETS_MS = {"sne_1242x375": 10.0, "sne_1280x720": 25.0, "sne_2048x1024": 60.0, "projection": 3.0,
              "densify_linear": 40.0, "kitti_frame": 100.0, "cityscapes_frame": 150.0, "synth_kitti_frame": 1000.0}
"""Issue 26's targets (ms); the SNE rows also need >= 25x their baseline (``speedup`` in the JSON)."""
# A typical Cityscapes camera (camera/*.json): intrinsics (px) and stereo baseline (m)
CITYSCAPES_K = np.array([[2262.52, 0, 1096.98], [0, 2265.30, 513.137], [0, 0, 1]])
CITYSCAPES_BASELINE = 0.209313


@dataclass(frozen=True)
class BenchConfig:
    """Benchmark settings.

    Attributes:
        repeats: timed runs per measurement and per baseline (the medians are reported).
        threads: torch threads; 0 = all cores of this machine.
        real_root: folder of the real sample files (``None``: the project's ``../shared/data/real``);
            missing files are replaced by synthetic inputs of the same size.
        baselines: also time the naive baselines (slow: seconds).
        convert_frames: frames of the synthetic KITTI tree converted with ``--jobs 2`` against ``--jobs 1``
            (``convert_kitti_jobs2``; 0 = skip).
    """

    repeats: int = 5
    threads: int = 0
    real_root: str | None = None
    baselines: bool = True
    convert_frames: int = 12

    def __post_init__(self) -> None:
        if self.repeats < 1:
            raise ConfigError(f"bench.repeats: expected an integer >= 1, got {self.repeats}")
        if self.threads < 0:
            raise ConfigError(f"bench.threads: expected 0 (all cores) or a positive integer, got {self.threads}")
        if self.convert_frames < 0:
            raise ConfigError(f"bench.convert_frames: expected an integer >= 0, got {self.convert_frames}")


@dataclass(frozen=True)
class Timing:
    """One benchmark row: medians in milliseconds."""

    name: str
    size: str
    source: str
    median_ms: float
    target_ms: float | None
    baseline: str | None
    baseline_ms: float | None

    @property
    def speedup(self) -> float | None:
        return self.baseline_ms / self.median_ms if self.baseline_ms else None

    def to_dict(self) -> dict[str, Any]:
        out = dict(self.__dict__)
        out["speedup"] = self.speedup
        out["meets_target"] = None if self.target_ms is None else self.median_ms <= self.target_ms
        return out


def median_time(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> float:
    """Median wall time in seconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones (both
    benchmarks, ``psvdata bench`` and ``psvnet bench``, time with it)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def sne_conv2d_reference(depth: np.ndarray, K: np.ndarray, *, horizon_mask: bool = True) -> np.ndarray:
    """Direct port of the published SNE estimator (every difference an ``F.conv2d``); the baseline.

    Args:
        depth: (H,W) metres, 0 = invalid. K: (3,3) or (3,4); only fx, fy, cx, cy are used.

    Returns:
        (3,H,W) float32 normals.
    """
    import torch
    import torch.nn.functional as F

    z = torch.from_numpy(np.array(depth, dtype=np.float32)).view(1, 1, *depth.shape)
    k = np.asarray(K, dtype=np.float32)
    fx, fy, cx, cy = (float(v) for v in (k[0, 0], k[1, 1], k[0, 2], k[1, 2]))
    h, w = depth.shape
    v_map = torch.arange(h, dtype=torch.float32).view(1, 1, h, 1).expand(1, 1, h, w)
    u_map = torch.arange(w, dtype=torch.float32).view(1, 1, 1, w).expand(1, 1, h, w)
    Y = z * (v_map - cy) / fx
    X = z * (u_map - cx) / fx
    if horizon_mask:
        z[Y <= 0] = 0
        Y[Y <= 0] = 0
    z[torch.isnan(z)] = 0
    inv = torch.ones(1, 1, h, w) / z

    def conv(image: torch.Tensor, taps: list[float]) -> torch.Tensor:
        return F.conv2d(image, torch.tensor(taps, dtype=torch.float32).view(1, 1, 3, 3), padding=1)

    nx = conv(inv, [0, 0, 0, -1, 0, 1, 0, 0, 0]) * fx
    ny = conv(inv, [0, -1, 0, 0, 0, 0, 0, 1, 0]) * fy
    phi = torch.atan(ny / nx) + torch.ones(1, 1, h, w) * 3.141592657
    sums = [torch.zeros(1, 1, h, w) for _ in range(3)]
    for q in (0, 1, 2, 3, 5, 6, 7, 8):
        taps = [0.0] * 9
        taps[4], taps[q] = 1.0, -1.0
        dx, dy, dz = conv(X, taps), conv(Y, taps), conv(z, taps)
        nz = (nx * dx + ny * dy) / dz
        norm = torch.sqrt(nx * nx + ny * ny + nz * nz)
        for total, comp in zip(sums, (nx, ny, nz), strict=True):
            unit = comp / norm
            unit[torch.isnan(unit)] = 0
            total += unit
    theta = -torch.atan((sums[0] * torch.cos(phi) + sums[1] * torch.sin(phi)) / sums[2])
    n = [torch.sin(theta) * torch.cos(phi), torch.sin(theta) * torch.sin(phi), torch.cos(theta)]
    bad = torch.isnan(n[2])
    n[0][bad], n[1][bad], n[2][bad] = 0, 0, -1
    sign = torch.where(n[1] > 0, -1.0, 1.0)
    return torch.cat([c * sign for c in n], dim=1)[0].numpy()


def _loop_projection(points: np.ndarray, matrix: np.ndarray, height: int, width: int) -> np.ndarray:
    """Per-point loop projection (the unvectorised baseline)."""
    depth = np.zeros((height, width), np.float32)
    for p in points:
        x = matrix @ np.array([p[0], p[1], p[2], 1.0])
        if x[2] <= 0:
            continue
        col, row = int(np.floor(x[0] / x[2] + 0.5)), int(np.floor(x[1] / x[2] + 0.5))
        if 0 <= col < width and 0 <= row < height and (depth[row, col] == 0 or x[2] < depth[row, col]):
            depth[row, col] = x[2]
    return depth


def _synthetic_road_depth(height: int, width: int, K: np.ndarray) -> np.ndarray:
    """A flat road 1.65 m below the camera with a wall 30 m ahead and nothing above the horizon."""
    v = np.arange(height, dtype=np.float64)[:, None]
    with np.errstate(divide="ignore"):
        road = np.where(v > K[1, 2], 1.65 * K[1, 1] / (v - K[1, 2]), 0.0)
    depth = np.minimum(np.where(road > 0, road, np.inf), 30.0)
    depth = np.broadcast_to(depth, (height, width)).copy()
    depth[: int(K[1, 2]) - 40] = 0
    return depth.astype(np.float32)


def _kitti_calib() -> dict[str, np.ndarray]:
    """A typical KITTI calibration (for the synthetic scan)."""
    return {
        "P2": np.array([[721.5, 0, 609.6, 44.9], [0, 721.5, 172.9, 0.2], [0, 0, 1, 0.003]]),
        "R0_rect": np.eye(3),
        "Tr_velo_to_cam": np.array([[0.0, -1, 0, 0], [0, 0, -1, -0.08], [1, 0, 0, -0.27]]),
    }


def _synthetic_scan(n: int, seed: int = 0) -> np.ndarray:
    """(n,4) float32 scan: 64 rings on a ground plane 1.73 m below the sensor, walls at 40 m."""
    rng = np.random.default_rng(seed)
    elevation = np.deg2rad(rng.choice(np.linspace(-24.8, 2.0, 64), n))
    azimuth = rng.uniform(-np.pi, np.pi, n)
    ground = np.where(elevation < 0, 1.73 / np.tan(-np.minimum(elevation, -1e-3)), np.inf)
    rng_xy = np.minimum(ground, 40.0)
    pts = np.stack([rng_xy * np.cos(azimuth), rng_xy * np.sin(azimuth), rng_xy * np.tan(elevation),
                    rng.uniform(0, 1, n)], axis=1)
    return pts.astype(np.float32)


def kitti_depth_frame(real: Path | None = None) -> tuple[np.ndarray, np.ndarray, str]:
    """A raw KITTI ``depth_u16`` frame: the real um_000000 under ``real`` (default the project's sample
    files), else a synthetic road of the same size.

    Returns:
        (375,1242) uint16 depth in millimetres (0 = none), the (3,3) intrinsics K and a description.
    """
    from psvdata.io import read_png_u16
    from psvdata.readers.kitti import read_kitti_calib

    kitti = (DEFAULT_REAL_ROOT if real is None else Path(real)) / "kitti_road" / "testing"
    if (kitti / "depth_u16" / "um_000000.png").is_file() and (kitti / "calib" / "um_000000.txt").is_file():
        K = read_kitti_calib(kitti / "calib" / "um_000000.txt").K
        return read_png_u16(kitti / "depth_u16" / "um_000000.png"), K, "real depth_u16 um_000000"
    K = _kitti_calib()["P2"][:, :3]
    return np.round(_synthetic_road_depth(375, 1242, K) * 1000.0).astype(np.uint16), K, "synthetic road"


def _inputs(real: Path) -> dict[str, Any]:
    """Real inputs where present, synthetic ones of the same sizes otherwise."""
    from psvdata.io import read_png_u16
    from psvdata.readers.kitti import read_kitti_calib, read_velodyne
    from psvdata.readers.orfd import read_orfd_calib

    out: dict[str, Any] = {}
    raw, out["kitti_K"], out["kitti_src"] = kitti_depth_frame(real)
    out["kitti_depth"] = raw.astype(np.float32) / 1000.0
    orfd = real / "orfd" / "testing" / "y0613_1242"
    calibs = sorted((orfd / "calib").glob("*.txt")) if orfd.is_dir() else []
    if calibs and (orfd / "dense_depth" / f"{calibs[0].stem}.png").is_file():
        out["orfd_depth"] = read_png_u16(orfd / "dense_depth" / f"{calibs[0].stem}.png").astype(np.float32) / 256.0
        out["orfd_K"] = read_orfd_calib(calibs[0]).cam_K
        out["orfd_src"] = f"real ORFD dense_depth {calibs[0].stem}"
    else:
        out["orfd_K"] = np.array([[1487.8, 0, 625.0], [0, 1471.1, 376.5], [0, 0, 1]])
        out["orfd_depth"] = _synthetic_road_depth(720, 1280, out["orfd_K"])
        out["orfd_src"] = "synthetic road"
    scan = real / "kitti_object" / "training"
    if (scan / "velodyne" / "000001.bin").is_file() and (scan / "calib" / "000001.txt").is_file():
        real_calib = read_kitti_calib(scan / "calib" / "000001.txt")
        calib = {"P2": real_calib.P2, "R0_rect": real_calib.R0_rect, "Tr_velo_to_cam": real_calib.Tr_velo_to_cam}
        out["points"] = read_velodyne(scan / "velodyne" / "000001.bin")
        out["scan_files"] = (scan / "velodyne" / "000001.bin", scan / "calib" / "000001.txt",
                             scan / "image_2" / "000001.png")
        out["scan_src"] = "real HDL-64E scan kitti_object 000001"
    else:
        calib = _kitti_calib()
        out["points"] = _synthetic_scan(SYNTHETIC_POINTS)
        out["scan_src"] = f"synthetic {SYNTHETIC_POINTS} points"
    out["calib"] = (calib["P2"].reshape(3, 4), calib["R0_rect"].reshape(3, 3), calib["Tr_velo_to_cam"].reshape(3, 4))
    return out


def run_bench(config: BenchConfig, *, progress: bool = False) -> list[Timing]:
    """Run every measurement and return the rows (medians in ms).

    Args:
        config: repeats, threads, real-data root, baselines on/off.
        progress: show a tqdm bar over the measurements.
    """
    import torch

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(_threads(config))
    try:
        return _run(config, progress)
    finally:
        torch.set_num_threads(previous_threads)


def _threads(config: BenchConfig) -> int:
    return config.threads or os.cpu_count() or 1


def _run(config: BenchConfig, progress: bool) -> list[Timing]:
    from tqdm import tqdm

    from psvdata.geometry import densify_depth, lidar_to_depth, sne_normals, velo_to_image_matrix
    from psvdata.memory import keep_freed_memory
    from psvdata.synth.kitti import KittiSynthConfig, make_kitti_frame, write_kitti_frame

    keep_freed_memory()  # as psvdata convert's processes do: every measurement (ours and baselines) runs so
    data = _inputs(Path(config.real_root) if config.real_root else DEFAULT_REAL_ROOT)
    n = config.repeats
    points, (p2, r0, tr) = data["points"], data["calib"]
    h, w = 375, 1242
    sparse = lidar_to_depth(points, p2, r0, tr, h, w)

    def griddata_linear() -> np.ndarray:
        from scipy.interpolate import LinearNDInterpolator

        rows, cols = np.nonzero(sparse)
        interp = LinearNDInterpolator(np.stack([cols, rows], 1).astype(float), sparse[rows, cols], fill_value=0)
        v, u = np.mgrid[:h, :w]
        return interp(np.stack([u.ravel(), v.ravel()], 1).astype(float)).reshape(h, w)

    subset = points[:: max(1, len(points) // 10_000)]
    matrix = velo_to_image_matrix(p2, r0, tr)
    synth_config, synth_count = KittiSynthConfig(), iter(range(10**6))

    def synth_frame() -> None:
        i = next(synth_count)
        frame = make_kitti_frame(synth_config, "training", ("um", "umm", "uu")[i % 3], i)
        with tempfile.TemporaryDirectory() as tmp:
            write_kitti_frame(frame, Path(tmp), None, "training")

    kd, kk, od, ok = data["kitti_depth"], data["kitti_K"], data["orfd_depth"], data["orfd_K"]
    cd = _synthetic_road_depth(1024, 2048, CITYSCAPES_K)
    with tempfile.TemporaryDirectory() as folder:
        kitti_frame, kitti_src = _kitti_frame(data, Path(folder))
        cityscapes_frame = _cityscapes_frame(Path(folder))
        Job = tuple[str, str, str, Callable[[], Any], str | None, Callable[[], Any] | None, float, float]
        jobs: list[Job] = [
            ("sne_1242x375", f"{kd.shape[1]}x{kd.shape[0]}", data["kitti_src"],
             lambda: sne_normals(kd, kk, horizon_mask=True), "published conv2d SNE",
             lambda: sne_conv2d_reference(kd, kk), 1.0, 1.0),
            ("sne_1280x720", f"{od.shape[1]}x{od.shape[0]}", data["orfd_src"],
             lambda: sne_normals(od, ok), "published conv2d SNE",
             lambda: sne_conv2d_reference(od, ok, horizon_mask=False), 1.0, 1.0),
            ("sne_2048x1024", "2048x1024", "synthetic road, Cityscapes intrinsics",
             lambda: sne_normals(cd, CITYSCAPES_K), "published conv2d SNE",
             lambda: sne_conv2d_reference(cd, CITYSCAPES_K, horizon_mask=False), 1.0, 1.0),
            ("projection", f"{len(points)} points", data["scan_src"],
             lambda: lidar_to_depth(points, p2, r0, tr, h, w), f"per-point loop (on {len(subset)} points, scaled)",
             lambda: _loop_projection(subset, matrix, h, w), 1.0, len(points) / len(subset)),
            ("densify_linear", f"{w}x{h}, {int((sparse > 0).sum())} samples", data["scan_src"],
             lambda: densify_depth(sparse, "linear"), "scipy LinearNDInterpolator", griddata_linear, 1.0, 1.0),
            ("densify_nearest", f"{w}x{h}", data["scan_src"], lambda: densify_depth(sparse, "nearest"), None, None,
             1.0, 1.0),
            ("kitti_frame", f"{w}x{h}, 1 core", kitti_src, _one_core(kitti_frame), None, None, 1.0, 1.0),
            ("cityscapes_frame", "2048x1024, 1 core", "synthetic road disparity: read + depth + SNE + write",
             _one_core(cityscapes_frame), None, None, 1.0, 1.0),
            ("synth_kitti_frame", f"{w}x{h} + 64-beam scan", "psvdata synth kitti: render + write",
             synth_frame, None, None, 1.0, 1.0),
        ]
        if config.convert_frames:
            frames = config.convert_frames
            jobs2, jobs1 = _convert_runs(Path(folder), frames)
            jobs.append(("convert_kitti_jobs2", f"{frames} frames {w}x{h}, ms per frame",
                         "psvdata convert kitti of a synthetic tree, --jobs 2 (whole runs, pool start included)",
                         jobs2, "--jobs 1", jobs1 if config.baselines else None, 1 / frames, 1 / frames))
        rows: list[Timing] = []
        for name, size, source, fn, base_name, base_fn, scale, base_scale in tqdm(jobs, desc="bench", unit="test",
                                                                                   disable=not progress):
            ours, base = paired_medians_ms(fn, base_fn if config.baselines else None, n)
            base = None if base is None else base * base_scale
            rows.append(Timing(name, size, source, ours * scale, TARGETS_MS.get(name), base_name if base else None,
                               base))
    return rows


def paired_medians_ms(fn: Callable[[], Any], baseline: Callable[[], Any] | None, repeats: int
                      ) -> tuple[float, float | None]:
    """Medians (ms) of ``repeats`` calls of ``fn`` and of ``baseline``, called alternately after one warm-up
    each, so that a change in machine load hits both alike. Without a baseline: ``(median, None)``."""
    if baseline is None:
        return 1000.0 * median_time(fn, repeats), None
    fn()
    baseline()
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for f, record in zip((fn, baseline), times, strict=True):
            start = time.perf_counter()
            f()
            record.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times[0]), 1000.0 * statistics.median(times[1])


def _convert_runs(folder: Path, frames: int) -> tuple[Callable[[], None], Callable[[], None]]:
    """Write a synthetic KITTI raw tree of ``frames`` training frames (um, umm) into ``folder``; return two
    functions that convert all of it into a fresh prepared folder, with ``--jobs 2`` and with ``--jobs 1``."""
    import shutil

    from psvdata.convert import convert, make_config
    from psvdata.synth.kitti import KittiSynthConfig, make_kitti_frame, write_kitti_frame

    raw, prepared, synth = folder / "raw_kitti", folder / "prepared_kitti", KittiSynthConfig()
    for i in range(frames):
        write_kitti_frame(make_kitti_frame(synth, "training", ("um", "umm")[i % 2], i // 2), raw, None, "training")

    def runner(jobs: int) -> Callable[[], None]:
        def run() -> None:
            shutil.rmtree(prepared, ignore_errors=True)  # every frame converted, none up to date
            convert("kitti", raw, prepared, make_config("kitti", {"jobs": jobs}), progress=False)
        return run

    return runner(2), runner(1)


def _one_core(fn: Callable[[], Any]) -> Callable[[], Any]:
    """``fn`` run with one torch thread (SNE's bands then run in the calling thread)."""
    import torch

    def run() -> Any:
        previous = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return fn()
        finally:
            torch.set_num_threads(previous)

    return run


def _kitti_frame(data: dict[str, Any], folder: Path) -> tuple[Callable[[], None], str]:
    """One KITTI frame as ``psvdata convert kitti`` computes and writes it: read the scan (and calibration),
    project, densify (linear), SNE with the horizon mask, write the depth PNG, the normals and the RGB
    bytes into ``folder``. Returns the function and a description of its input."""
    from psvdata.convert import depth_to_png
    from psvdata.geometry import densify_depth, lidar_to_depth, sne_normals
    from psvdata.io import write_bytes, write_npy, write_png
    from psvdata.readers.kitti import read_kitti_calib, read_velodyne

    files = data.get("scan_files")
    if files is None:  # synthetic scan: read back from a .bin, the calibration from memory
        scan_path = folder / "scan.bin"
        data["points"].astype("<f4").tofile(scan_path)

        def read() -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
            return read_velodyne(scan_path), data["calib"]
    else:
        def read() -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
            calib = read_kitti_calib(files[1])
            return read_velodyne(files[0]), (calib.P2, calib.R0_rect, calib.Tr_velo_to_cam)
    image = files[2] if files is not None and files[2].is_file() else None

    def run() -> None:
        points, (p2, r0, tr) = read()
        depth = densify_depth(lidar_to_depth(points, p2, r0, tr, 375, 1242), "linear")
        normals = sne_normals(depth, p2[:, :3], horizon_mask=True)
        write_png(folder / "kitti_depth.png", depth_to_png(depth))
        write_npy(folder / "kitti_normals.npy", normals)
        if image is not None:
            write_bytes(folder / "kitti_rgb.png", image.read_bytes())

    source = data["scan_src"] + ": read + project + linear + SNE + write" + ("" if image is not None else " (no RGB)")
    return run, source


def _cityscapes_frame(folder: Path) -> Callable[[], None]:
    """One Cityscapes frame as ``psvdata convert cityscapes`` computes and writes it, at 2048x1024: read the
    disparity PNG, depth (``disparity_to_depth``), SNE, write the depth PNG and the normals (synthetic road
    disparity; the RGB, a byte copy in the conversion, is left out)."""
    from psvdata.convert import depth_to_png
    from psvdata.geometry import disparity_to_depth, sne_normals
    from psvdata.io import read_png_u16, write_npy, write_png

    depth = _synthetic_road_depth(1024, 2048, CITYSCAPES_K).astype(np.float64)
    fx = float(CITYSCAPES_K[0, 0])
    with np.errstate(divide="ignore"):
        raw = np.where(depth > 0, np.rint(CITYSCAPES_BASELINE * fx / depth * 256.0) + 1, 0)
    write_png(folder / "disparity.png", np.clip(raw, 0, 65535).astype(np.uint16))

    def run() -> None:
        d = disparity_to_depth(read_png_u16(folder / "disparity.png"), CITYSCAPES_BASELINE, fx)
        normals = sne_normals(d, CITYSCAPES_K)
        write_png(folder / "cityscapes_depth.png", depth_to_png(d))
        write_npy(folder / "cityscapes_normals.npy", normals)

    return run


def machine_info(config: BenchConfig) -> dict[str, Any]:
    """Where the numbers come from: date, CPU, cores, torch threads, load average, library versions."""
    import datetime
    import platform

    import numba
    import scipy
    import torch

    cpu = platform.processor() or platform.machine()
    if Path("/proc/cpuinfo").is_file():
        names = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                 if line.startswith("model name")]
        cpu = names[0] if names else cpu
    return {
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "torch_threads": _threads(config),
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "repeats": config.repeats,
    }


def format_table(rows: list[Timing]) -> str:
    """A plain-text table of the medians, targets, baselines and speed-ups."""
    header = f"{'measurement':<16} {'size':<28} {'median ms':>10} {'target':>8} {'baseline ms':>12} {'speed-up':>9}"
    lines = [header, "-" * len(header)]
    for r in rows:
        target = f"{r.target_ms:.0f}" if r.target_ms is not None else "-"
        base = f"{r.baseline_ms:.1f}" if r.baseline_ms is not None else "-"
        speed = f"{r.speedup:.1f}x" if r.speedup is not None else "-"
        lines.append(f"{r.name:<16} {r.size:<28} {r.median_ms:>10.1f} {target:>8} {base:>12} {speed:>9}")
    baselines = sorted({f"{r.name}: {r.baseline}" for r in rows if r.baseline})
    sources = sorted({r.source for r in rows})
    if baselines:
        lines.append("baselines: " + "; ".join(baselines))
    lines.append("inputs: " + "; ".join(sources))
    return "\n".join(lines)
