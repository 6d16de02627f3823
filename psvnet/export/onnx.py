"""``psvnet export onnx``: PSV-Net's inference encoder E2 (IFE + GCN) as an ONNX graph.

Graph ``image`` (B, C, H, W) float32 -> ``polyline`` (B, T, 2) float32 vertex (x, y) pixel coordinates
of that image (pixel centres at integers, x right, y down); the batch axis is dynamic. ``C`` is E2's
input: the surface normals (3 channels in [-1, 1], PSV-Net's default ``net2_input``), RGB in [0, 1], or
both (RGB then normals, 6 channels). At the checkpoint's input size the graph is E2 itself; at another
size (H, W) it first resizes the image to the input size (bilinear, half-pixel centres, as
:class:`psvnet.Predictor` resizes normals) and maps the vertices back to (H, W) pixels, so a camera's
frames (or their SNE normals) can be fed as they are.

The navigable mask is the polygon of the polyline closed by the auxiliary bottom points
(:func:`psvnet.render.auxiliary_points`), e.g. ``cv2.fillPoly``; the renderer itself is not part of
the graph. The SNE normal step is not exported: its in-place tensor arithmetic (``out=`` arguments)
does not trace to ONNX; compute normals with :func:`psvdata.geometry.normals.sne_normals`.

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
from psvnet.checkpoint import load_method

OPSET = 17
INPUT_NAME = "image"
OUTPUT_NAME = "polyline"


class E2Graph(nn.Module):
    """E2 of a PSV-Net for images of ``size`` (resize in, vertices mapped back out when it differs)."""

    def __init__(self, net2: nn.Module, input_size: tuple[int, int], size: tuple[int, int]) -> None:
        super().__init__()
        self.net2 = net2
        self.input_size = tuple(input_size)
        self.size = tuple(size)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, T, 2) vertices in pixels of the (H, W) image."""
        if self.size == self.input_size:
            return self.net2(image)[-1]
        small = F.interpolate(image, size=self.input_size, mode="bilinear", align_corners=False)
        poly = self.net2(small)[-1]
        scale = poly.new_tensor([self.size[1] / self.input_size[1], self.size[0] / self.input_size[0]])
        return (poly + 0.5) * scale - 0.5


@dataclass(frozen=True)
class OnnxExport:
    """What :func:`export_onnx` wrote: the file, the graph's image size (H, W), channels and vertices,
    and the max |onnxruntime - PyTorch| vertex difference in pixels on a seeded random batch (None when
    not checked)."""

    path: Path
    size: tuple[int, int]
    channels: int
    vertices: int
    max_error_px: float | None


def e2_graph(method: Any, size: tuple[int, int] | None = None) -> tuple[E2Graph, int]:
    """The exportable E2 module of a PSV-Net method and its input channels."""
    if not hasattr(method, "net2"):
        raise ConfigError(f"export onnx: only PSV-Net (method 'psv') has the polyline encoder E2; got method "
                          f"{getattr(method, 'name', type(method).__name__)!r}")
    size = tuple(method.input_size) if size is None else (int(size[0]), int(size[1]))
    if min(size) < 8:
        raise ConfigError(f"export onnx: --size must be at least 8x8 pixels, got {size[0]}x{size[1]}")
    channels = 6 if method.config.net2_input == "both" else 3
    return E2Graph(method.net2, method.input_size, size).eval(), channels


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
                check: bool = True) -> OnnxExport:
    """Export E2 of a PSV-Net checkpoint to ``out`` (atomic write) and check it with onnxruntime.

    Args:
        checkpoint: ``model.pt`` of ``psvnet train`` (method ``psv``).
        out: the ``.onnx`` file.
        size: (H, W) of the images the graph takes (default the checkpoint's input size).
        check: run the graph with onnxruntime on a seeded random batch of 2 and record the max vertex
            difference against PyTorch.
    """
    method, ckpt = load_method(checkpoint)
    out = Path(out)
    graph, channels = save_e2(method, out, size, {"method": ckpt["method"], "git_rev": str(ckpt.get("git_rev")),
                                                  "checkpoint": str(checkpoint)})
    error = None
    if check:
        example = _example(channels, graph.size)
        with torch.no_grad():
            reference = graph(example).numpy()
        error = float(np.abs(run_onnx(out, example.numpy()) - reference).max())
    return OnnxExport(out, graph.size, channels, method.config.vertices, error)


def _add_metadata(path: Path, values: dict[str, str]) -> None:
    import onnx

    model = onnx.load(str(path))
    for key, value in values.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def onnx_session(path: str | Path, threads: int | None = None) -> Any:
    """An onnxruntime CPU session of an exported graph (``threads``: intra-op threads, None = default)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    if threads is not None:
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def run_onnx(path_or_session: Any, image: np.ndarray) -> np.ndarray:
    """Run an exported E2 graph: (B, C, H, W) float32 -> (B, T, 2) float32 vertices."""
    session = onnx_session(path_or_session) if isinstance(path_or_session, (str, Path)) else path_or_session
    return session.run([OUTPUT_NAME], {INPUT_NAME: np.ascontiguousarray(image, dtype=np.float32)})[0]
