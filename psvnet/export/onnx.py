"""``psvnet export onnx``: PSV-Net's inference encoder E2 (IFE + GCN) as an ONNX graph.

Graph ``image`` (B, C, H, W) float32 -> ``polyline`` (B, T, 2) float32 vertex (x, y) pixel coordinates
of that image (pixel centres at integers, x right, y down); the batch axis is dynamic. ``C`` is E2's
input: the surface normals (3 channels in [-1, 1], PSV-Net's default ``net2_input``), RGB in [0, 1], or
both (RGB then normals, 6 channels). At the checkpoint's input size the graph is E2 itself; at another
size (H, W) it first resizes the image to the input size (as :class:`psvnet.Predictor` does: the area
mean of the measured normals, RGB by area weights) and maps the vertices back to (H, W) pixels, so a camera's
frames (or their SNE normals) can be fed as they are.

The navigable mask is the polygon of the polyline closed by the auxiliary bottom points
(:func:`psvnet.render.auxiliary_points`), e.g. ``cv2.fillPoly``; the renderer itself is not part of
the graph.

The SNE normal step is a second graph (:class:`SNEGraph`, ``save_sne``): ``depth`` (B, 1, H, W) float32
metres (0 = none) and ``intrinsics`` (B, 4) = fx, fy, cx, cy -> ``normals`` (B, 3, H, W), with the
checkpoint's horizon mask built in. :func:`psvdata.geometry.normals.sne_normals` itself does not trace
(its torch path computes in place with ``out=`` arguments, its CPU path is a numba kernel), so the graph
is an out-of-place transcription of the same steps in the same operation order; the tests compare it
with ``sne_normals`` on real KITTI depth (same invalid pixels, max difference below 1e-4).

Decision: the legacy TorchScript exporter (``dynamo=False``, opset 17: LayerNorm and GridSample are
native ops), which needs no extra dependency; the graph's metadata records the method, input size,
``net2_input``, vertices and the checkpoint's git revision.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from psvdata.errors import ConfigError
from psvdata.io import atomic_path
from psvnet.checkpoint import load_method, training_horizon_mask
from psvnet.resample import area_resize, resize_normals_batch

OPSET = 17
INPUT_NAME = "image"
OUTPUT_NAME = "polyline"


class E2Graph(nn.Module):
    """E2 of a PSV-Net for images of ``size`` (resize in, vertices mapped back out when it differs)."""

    def __init__(self, net2: nn.Module, input_size: tuple[int, int], size: tuple[int, int], net2_input: str) -> None:
        super().__init__()
        self.net2 = net2
        self.input_size = tuple(input_size)
        self.size = tuple(size)
        self.net2_input = net2_input

    def resize(self, image: torch.Tensor) -> torch.Tensor:
        """The image brought to the input size as :class:`psvnet.Predictor` does: normals as the area mean
        of the measured normals (:func:`psvnet.resample.resize_normals_batch`), RGB by area weights."""
        if self.net2_input == "normals":
            return resize_normals_batch(image, self.input_size)
        if self.net2_input == "rgb":
            return area_resize(image, self.input_size)
        return torch.cat([area_resize(image[:, :3], self.input_size),
                          resize_normals_batch(image[:, 3:], self.input_size)], 1)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, T, 2) vertices in pixels of the (H, W) image."""
        if self.size == self.input_size:
            return self.net2(image)[-1]
        poly = self.net2(self.resize(image))[-1]
        scale = poly.new_tensor([self.size[1] / self.input_size[1], self.size[0] / self.input_size[0]])
        return (poly + 0.5) * scale - 0.5


class SNEGraph(nn.Module):
    """SNE normals (data-spec section 5) in out-of-place torch ops that trace to ONNX.

    Args:
        horizon_mask: the KITTI horizon mask (Y <= 0 invalid), as the training data was converted.
    """

    NEIGHBOURS = ((0, 0), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1), (2, 2))  # sne_normals' order

    def __init__(self, horizon_mask: bool) -> None:
        super().__init__()
        self.horizon_mask = bool(horizon_mask)

    def forward(self, depth: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
        """(B, 1, H, W) metres and (B, 4) fx, fy, cx, cy -> (B, 3, H, W) unit normals ((0, 0, -1) invalid)."""
        _, _, h, w = depth.shape
        fx, fy, cx, cy = (intrinsics[:, i].reshape(-1, 1, 1, 1) for i in range(4))
        v = torch.arange(h, dtype=torch.float32).view(1, 1, h, 1)
        u = torch.arange(w, dtype=torch.float32).view(1, 1, 1, w)
        Z = depth
        Y = Z * (v - cy) / fx
        X = Z * (u - cx) / fx
        if self.horizon_mask:
            above = Y <= 0
            Z = torch.where(above, torch.zeros_like(Z), Z)
            Y = torch.where(above, torch.zeros_like(Y), Y)
        Z = torch.where(torch.isnan(Z), torch.zeros_like(Z), Z)
        D = torch.reciprocal(Z)
        poisoned = F.max_pool2d(torch.isinf(D).float(), 3, stride=1, padding=1) > 0
        Dp = F.pad(D, (1, 1, 1, 1))
        nan = torch.full_like(Z, float("nan"))
        nx = torch.where(poisoned, nan, (Dp[:, :, 1:-1, 2:] - Dp[:, :, 1:-1, :-2]) * fx)
        ny = torch.where(poisoned, nan, (Dp[:, :, 2:, 1:-1] - Dp[:, :, :-2, 1:-1]) * fy)
        phi = torch.atan(ny / nx) + float(np.float32(np.pi))
        nxy2 = nx * nx + ny * ny
        Xp, Yp, Zp = (F.pad(t, (1, 1, 1, 1)) for t in (X, Y, Z))
        sums = [torch.zeros_like(Z) for _ in range(3)]
        for dy, dx in self.NEIGHBOURS:
            nz = (nx * (X - Xp[:, :, dy:dy + h, dx:dx + w]) + (Y - Yp[:, :, dy:dy + h, dx:dx + w]) * ny) / (
                Z - Zp[:, :, dy:dy + h, dx:dx + w])
            norm = torch.sqrt(nz * nz + nxy2)
            for k, comp in enumerate((nx, ny, nz)):
                unit = comp / norm
                sums[k] = sums[k] + torch.where(torch.isnan(unit), torch.zeros_like(unit), unit)
        a, s = torch.cos(phi), torch.sin(phi)
        theta = -torch.atan((sums[0] * a + sums[1] * s) / sums[2])
        sin_t = torch.sin(theta)
        n = [sin_t * a, sin_t * s, torch.cos(theta)]
        invalid = torch.isnan(n[2])
        n = [torch.where(invalid, torch.full_like(c, fill), c) for c, fill in zip(n, (0.0, 0.0, -1.0), strict=True)]
        sign = torch.where(n[1] > 0, -torch.ones_like(n[1]), torch.ones_like(n[1]))
        return torch.cat([c * sign for c in n], dim=1)


def save_sne(out: str | Path, size: tuple[int, int], horizon_mask: bool) -> SNEGraph:
    """Write the SNE graph for (H, W) = ``size`` depth maps to ``out`` (atomic; dynamic batch axis)."""
    graph = SNEGraph(horizon_mask).eval()
    depth = torch.rand(2, 1, *size, generator=torch.Generator().manual_seed(0)) * 20 + 1
    intrinsics = torch.tensor([[size[1], size[1], size[1] / 2, size[0] / 2]] * 2, dtype=torch.float32)
    with atomic_path(out, suffix=".onnx.tmp") as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        axes = {"depth": {0: "batch"}, "intrinsics": {0: "batch"}, "normals": {0: "batch"}}
        torch.onnx.export(graph, (depth, intrinsics), str(tmp), input_names=["depth", "intrinsics"],
                          output_names=["normals"], dynamic_axes=axes, opset_version=OPSET, dynamo=False)
        _add_metadata(tmp, {"graph": "sne_normals", "image_size": f"{size[0]}x{size[1]}",
                            "horizon_mask": str(bool(horizon_mask))})
    return graph


@dataclass(frozen=True)
class OnnxExport:
    """What :func:`export_onnx` wrote: the file, the graph's image size (H, W), channels and vertices,
    the max |onnxruntime - PyTorch| vertex difference in pixels on a seeded random batch (None when not
    checked), and the SNE graph with its max normal difference against ``sne_normals`` (None when not
    written / checked)."""

    path: Path
    size: tuple[int, int]
    channels: int
    vertices: int
    max_error_px: float | None
    sne_path: Path | None = None
    sne_max_error: float | None = None


def e2_graph(method: Any, size: tuple[int, int] | None = None) -> tuple[E2Graph, int]:
    """The exportable E2 module of a PSV-Net method and its input channels."""
    if not method.renders_polyline:
        raise ConfigError(f"export onnx: only PSV-Net (method 'psv') has the polyline encoder E2; got method "
                          f"{getattr(method, 'name', type(method).__name__)!r}")
    if method.net2_reads_barrier:
        raise ConfigError("export onnx: this PSV-Net starts Net-II from each frame's barrier region (net2_init: "
                          "barrier) or reads it as an input channel (net2_barrier), a connected-component labelling "
                          "outside the graph; only a fixed or a learned (net2_init: columns) start exports to ONNX: "
                          "use the torch engine")
    size = tuple(method.input_size) if size is None else (int(size[0]), int(size[1]))
    if min(size) < 8:
        raise ConfigError(f"export onnx: --size must be at least 8x8 pixels, got {size[0]}x{size[1]}")
    channels = 6 if method.config.net2_input == "both" else 3
    return E2Graph(method.net2, method.input_size, size, method.config.net2_input).eval(), channels


def _example(channels: int, size: tuple[int, int], batch: int = 2) -> torch.Tensor:
    """A seeded random batch of unit vectors (B, C, H, W): the tracing input and the parity check's."""
    g = torch.Generator().manual_seed(0)
    return torch.nn.functional.normalize(torch.randn(batch, channels, *size, generator=g), dim=1)


def save_e2(method: Any, out: str | Path, size: tuple[int, int] | None = None,
            metadata: dict[str, str] | None = None) -> tuple[E2Graph, int]:
    """Write E2 of a PSV-Net method as an ONNX graph to ``out`` (atomic); returns the module and its channels."""
    graph, channels = e2_graph(method, size)
    h, w = graph.size
    meta = {"input_size": f"{method.input_size[0]}x{method.input_size[1]}", "image_size": f"{h}x{w}",
            "net2_input": method.config.net2_input, "vertices": str(method.config.vertices), **(metadata or {})}
    with atomic_path(out, suffix=".onnx.tmp") as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation and tracer notes
        axes = {INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}}
        torch.onnx.export(graph, (_example(channels, (h, w)),), str(tmp), input_names=[INPUT_NAME],
                          output_names=[OUTPUT_NAME], dynamic_axes=axes, opset_version=OPSET, dynamo=False)
        _add_metadata(tmp, meta)
    return graph, channels


def export_onnx(checkpoint: str | Path, out: str | Path, size: tuple[int, int] | None = None, *,
                check: bool = True, sne_out: str | Path | None = None) -> OnnxExport:
    """Export E2 of a PSV-Net checkpoint to ``out`` (atomic write) and check it with onnxruntime.

    Args:
        checkpoint: ``model.pt`` of ``psvnet train`` (method ``psv``).
        out: the ``.onnx`` file.
        size: (H, W) of the images the graph takes (default the checkpoint's input size).
        check: run the graph(s) with onnxruntime on seeded random inputs (batch 2) and record the max
            difference against PyTorch (vertices) and ``sne_normals`` (normals).
        sne_out: also write the SNE graph for depth maps of that size (horizon mask as the training data).
    """
    method, ckpt = load_method(checkpoint)
    out = Path(out)
    graph, channels = save_e2(method, out, size, {"method": ckpt["method"], "git_rev": str(ckpt.get("git_rev")),
                                                  "checkpoint": str(checkpoint)})
    error = sne_error = None
    if check:
        example = _example(channels, graph.size)
        with torch.no_grad():
            reference = graph(example).numpy()
        error = float(np.abs(run_onnx(out, example.numpy()) - reference).max())
    if sne_out is not None:
        sne = save_sne(sne_out, graph.size, training_horizon_mask(ckpt))
        if check:
            sne_error = _sne_error(Path(sne_out), graph.size, sne.horizon_mask)
    return OnnxExport(out, graph.size, channels, method.config.vertices, error,
                      None if sne_out is None else Path(sne_out), sne_error)


def _sne_error(path: Path, size: tuple[int, int], horizon_mask: bool) -> float:
    """Max |onnxruntime - sne_normals| of the SNE graph on a seeded depth (ground plane, 5 % holes)."""
    from psvdata.geometry.normals import sne_normals

    h, w = size
    rng = np.random.default_rng(0)
    K = np.array([[w, 0.0, w / 2], [0.0, w, h / 3], [0.0, 0.0, 1.0]], np.float32)
    rows = np.arange(h, dtype=np.float32)[:, None] - K[1, 2]
    depth = np.broadcast_to(np.where(rows > 0, 1.5 * K[1, 1] / np.maximum(rows, 1e-3), 40.0).clip(0, 40),
                            (h, w)).astype(np.float32) * rng.uniform(0.98, 1.02, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.05] = 0.0
    intrinsics = np.array([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]]], np.float32)
    got = onnx_session(path).run(["normals"], {"depth": depth[None, None], "intrinsics": intrinsics})[0][0]
    return float(np.abs(got - sne_normals(depth, K, horizon_mask=horizon_mask)).max())


def _add_metadata(path: Path, values: dict[str, str]) -> None:
    import onnx

    model = onnx.load(str(path))
    for key, value in values.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def onnx_session(path: str | Path, threads: int | None = None) -> Any:
    """An onnxruntime CPU session of an exported graph (``threads``: intra-op threads, None = default).

    Its threads sleep between runs instead of spinning (onnxruntime's default busy-waits after each run,
    which takes the cores from whatever runs next in the process: SNE, rendering, PyTorch in a comparison).
    """
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if threads is not None:
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def run_onnx(path_or_session: Any, image: np.ndarray) -> np.ndarray:
    """Run an exported E2 graph: (B, C, H, W) float32 -> (B, T, 2) float32 vertices."""
    session = onnx_session(path_or_session) if isinstance(path_or_session, (str, Path)) else path_or_session
    return session.run([OUTPUT_NAME], {INPUT_NAME: np.ascontiguousarray(image, dtype=np.float32)})[0]
