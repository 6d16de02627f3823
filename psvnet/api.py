"""``psvnet.Predictor``: a trained checkpoint as one call, depth (+ RGB) in, navigable mask and polyline out.

For a robot loop: no files are read or written after loading, inputs may be numpy or torch (on the
predictor's device), batched or single. One call runs the whole inference path of ``psvnet predict``:

1. SNE surface normals from the depth at the image's own resolution (:func:`psvdata.geometry.normals.sne_normals`,
   with the KITTI horizon mask when the training data used it);
2. the fed box (``fit``: whole image, or the bottom band) resized to the network input size as
   :class:`psvnet.data.PreparedDataset` resizes the training frames: normals as the area mean of the
   measured normals (:func:`psvnet.resample.resize_normals_batch`; on CPU its one-pass numba kernel
   :func:`psvnet.resample_numba.resize_normals_cpu`), RGB by exact area weights rounded to
   8-bit levels (``cv2.INTER_AREA`` on the 8-bit image; bilinear along an axis that is enlarged), on the
   predictor's device;
3. the method's forward pass (PSV-Net: only E2, in PyTorch or, with ``engine="onnxruntime"``, in an
   onnxruntime session of the graph ``psvnet export onnx`` writes);
4. PSV-Net's polyline mapped to the image's pixels and rendered there as the hard mask (other methods:
   the probability upsampled bilinearly and thresholded by :func:`psvnet.metrics.navigable`, ``p > 0.5``).

Example::

    predictor = Predictor.from_checkpoint("runs/kitti/psv/labels_0/model.pt", device="cpu")
    mask, polyline = predictor(depth_m, K)         # (H, W) bool, (T, 2) float32 pixels (x right, y down)
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F

from psvdata.geometry.normals import sne_normals
from psvdata.memory import keep_freed_memory
from psvnet.checkpoint import load_method, training_horizon_mask
from psvnet.methods.base import Method
from psvnet.metrics import navigable
from psvnet.resample import area_resize, crop_box, resize_normals_batch
from psvnet.resample_numba import resize_normals_cpu

Fit = Literal["resize", "bottom_crop"]
Engine = Literal["torch", "onnxruntime"]


def _as_tensor(x: Any, device: torch.device) -> torch.Tensor:
    return (x if torch.is_tensor(x) else torch.from_numpy(np.ascontiguousarray(x))).to(device)


def _stacked(x: Any, name: str) -> Any:
    """A list / tuple of frames stacked into one batch (torch when its items are), else ``x`` itself."""
    if not isinstance(x, (list, tuple)):
        return x
    sizes = list(dict.fromkeys(tuple(np.shape(item)) for item in x))
    if len(sizes) != 1:
        raise ValueError(f"{name}: expected a batch of frames of one size, found "
                         f"{'sizes ' + ', '.join(map(str, sizes)) if sizes else 'an empty list'} "
                         "(predict frames of different sizes in separate calls)")
    return torch.stack([torch.as_tensor(i) for i in x]) if torch.is_tensor(x[0]) else np.stack(x)


def _checked_K(K: Any, shape: tuple[int, int, int]) -> np.ndarray:
    """``K`` as float64 (3, 3|4) or (B, 3, 3|4), when finite with fx, fy > 0 and the principal point inside the
    (H, W) image (pixel centres at integers: ``-0.5 <= cx <= W - 0.5``, likewise cy), else a ValueError."""
    b, h, w = shape
    k = K.detach().cpu().double().numpy() if torch.is_tensor(K) else np.asarray(K, np.float64)
    if k.shape[-2:] not in ((3, 3), (3, 4)) or k.ndim not in (2, 3) or k.ndim == 3 and k.shape[0] not in (1, b):
        raise ValueError(f"K: expected (3, 3) or (3, 4), or ({b}, 3, 3) / ({b}, 3, 4) per frame, found {k.shape}")
    if not np.isfinite(k).all():
        raise ValueError(f"K: expected finite intrinsics, found {int((~np.isfinite(k)).sum())} NaN or infinite entries")
    for i, m in enumerate(k.reshape(-1, *k.shape[-2:])):
        fx, fy, cx, cy = m[0, 0], m[1, 1], m[0, 2], m[1, 2]
        where = f" (frame {i})" if k.ndim == 3 and b > 1 else ""
        if fx <= 0 or fy <= 0:
            raise ValueError(f"K: expected focal lengths fx, fy > 0 (pixels), found fx = {fx:g}, fy = {fy:g}{where}")
        if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
            raise ValueError(f"K: expected a principal point inside the {h}x{w} (HxW) image (cx in [-0.5, {w - 0.5}], "
                             f"cy in [-0.5, {h - 0.5}]), found cx = {cx:g}, cy = {cy:g}{where} (K at another "
                             "image size?)")
    return k


def _check_depth(z: torch.Tensor) -> None:
    """ValueError unless the (B, 1, H, W) depth is finite and >= 0 with some depth > 0 in every frame."""
    flat = z.flatten(1)
    low, high = torch.stack([flat.amin(1), flat.amax(1)]).tolist()  # one pass each; NaN propagates
    if not all(0.0 <= lo and hi < math.inf for lo, hi in zip(low, high, strict=True)):  # NaN fails too
        nan, inf, negative = torch.stack([z.isnan().sum(), z.isinf().sum(), ((z < 0) & z.isfinite()).sum()]).tolist()
        raise ValueError(f"depth: expected finite Z-depth in metres >= 0 (0 = no depth), found {nan} NaN, {inf} "
                         f"infinite and {negative} negative of {z.numel()} values (mark missing depth with 0)")
    empty = [i for i, hi in enumerate(high) if hi == 0]
    if empty:
        raise ValueError(f"depth: expected some depth > 0 in every frame, found none (all zero) in frame"
                         f"{'s' if len(empty) > 1 else ''} {', '.join(map(str, empty))} of {len(high)}")


def _e2_session(method: Method, device: torch.device, head: str | None) -> Any:
    """An onnxruntime CPU session of PSV-Net's E2 at its input size (exported into a temporary file)."""
    if device.type != "cpu" or not method.renders_polyline or head not in (None, "net2"):
        raise ValueError(f"engine 'onnxruntime' runs PSV-Net's E2 (head net2) on CPU; got method "
                         f"{method.name!r}, head {head!r}, device {device}")
    from psvnet.export.onnx import onnx_session, save_e2

    with tempfile.TemporaryDirectory(prefix="psvnet-e2-") as folder:
        path = Path(folder) / "e2.onnx"
        save_e2(method, path)
        return onnx_session(path, torch.get_num_threads())


class Predictor:
    """Inference with a trained method (see the module docstring).

    Args:
        method: a trained :class:`~psvnet.methods.base.Method` (eval mode).
        device: where it runs.
        head: sub-network (PSV-Net: ``net2`` default, ``net1``, ``prior``).
        fit: ``resize`` (whole image) or ``bottom_crop`` (see :func:`psvnet.resample.crop_box`).
        horizon_mask: SNE's KITTI horizon mask (Y <= 0 invalid), as the training data was converted.
        metadata: what the checkpoint records besides the weights (:func:`from_checkpoint` fills it).
        reuse_freed_memory: on CPU, call :func:`psvdata.memory.keep_freed_memory` (process-wide: glibc reuses
            freed memory instead of faulting each frame's tensors in again).
        engine: ``torch``, or ``onnxruntime`` for PSV-Net's E2 (head ``net2``) on CPU: E2 is exported as
            ``psvnet export onnx`` does when the predictor is built (seconds) and run in an onnxruntime
            session on ``torch.get_num_threads()`` threads; its vertices equal PyTorch's to ~1e-5 pixels.
    """

    def __init__(self, method: Method, device: str | torch.device = "cpu", *, head: str | None = None,
                 fit: Fit = "resize", horizon_mask: bool = False, metadata: dict[str, Any] | None = None,
                 reuse_freed_memory: bool = True, engine: Engine = "torch") -> None:
        if fit not in ("resize", "bottom_crop"):
            raise ValueError(f"fit must be 'resize' or 'bottom_crop', got {fit!r}")
        if engine not in ("torch", "onnxruntime"):
            raise ValueError(f"engine must be 'torch' or 'onnxruntime', got {engine!r}")
        self.device = torch.device(device)
        if reuse_freed_memory and self.device.type == "cpu":
            keep_freed_memory()
        self.method = method.to(self.device).eval()
        self.head = head
        self.fit = fit
        self.horizon_mask = bool(horizon_mask)
        self.input_size = method.input_size
        self.metadata = dict(metadata or {})
        needs = method.required_inputs(head)
        self.needs_rgb = "rgb" in needs
        self.engine = engine
        self._session = _e2_session(self.method, self.device, head) if engine == "onnxruntime" else None

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str | torch.device = "cpu", *, head: str | None = None,
                        fit: Fit = "resize", horizon_mask: bool | None = None,
                        reuse_freed_memory: bool = True, engine: Engine = "torch") -> Predictor:
        """Load ``model.pt`` of ``psvnet train``.

        Args:
            horizon_mask: None = as the training data was converted (the ``horizon_mask`` recorded in the
                checkpoint's data record; else on for KITTI-trained checkpoints, off otherwise).
        """
        method, ckpt = load_method(path, map_location=torch.device(device))
        if horizon_mask is None:
            horizon_mask = training_horizon_mask(ckpt)
        metadata = {k: v for k, v in ckpt.items() if k not in ("state_dict", "optimizers", "schedulers", "rng")}
        return cls(method, device, head=head, fit=fit, horizon_mask=horizon_mask, metadata=metadata,
                   reuse_freed_memory=reuse_freed_memory, engine=engine)

    def normals(self, depth: Any, K: Any) -> torch.Tensor:
        """SNE normals of a batch: depth (B, 1, H, W) metres (0 = none), K (3, 3) or (B, 3, 3) -> (B, 3, H, W)."""
        return sne_normals(depth, K, horizon_mask=self.horizon_mask)

    def __call__(self, depth: Any, K: Any, rgb: Any = None) -> tuple[Any, Any]:
        """Predict the navigable region of one frame or a batch.

        Args:
            depth: Z-depth in metres (0 = none): numpy (H, W) or (B, H, W), torch (H, W), (B, H, W) or (B, 1, H, W),
                or a list of (H, W) frames of one size. (H, W, 1) is refused, as are NaN, infinite or negative
                values and a frame without any depth > 0.
            K: intrinsics (3, 3) / (3, 4), or per frame (B, 3, 3) / (B, 3, 4) (numpy or torch), at the depth's size:
                finite, fx, fy > 0, principal point inside the image.
            rgb: the image, when the method reads it (PSV-Net with ``net2_input`` rgb/both, SNE-RoadSeg,
                OFF-Net): numpy (H, W, 3) / (B, H, W, 3), or torch (3, H, W) / (B, 3, H, W) (or a list of frames),
                uint8 0..255 or float in [0, 1] (float above 1 is refused).

        Raises:
            ValueError: an input outside this contract, saying which input, what was expected and what was found.

        Returns:
            ``(mask, polyline)``: mask (H, W) / (B, H, W) bool at the depth's resolution; polyline (T, 2) /
            (B, T, 2) float32 vertex (x, y) pixel coordinates there (pixel centres at integers), or None for
            methods without a polyline. numpy in, numpy out; torch in, torch out (on the predictor's device).
        """
        depth, rgb = _stacked(depth, "depth"), _stacked(rgb, "rgb")
        as_numpy = not torch.is_tensor(depth)
        z = _as_tensor(depth, self.device).float()
        single = z.ndim == 2
        if z.ndim == 3 and z.shape[-1] == 1:
            raise ValueError(f"depth: expected (H, W) or (B, H, W), found {tuple(z.shape)}, an (H, W, 1) image with "
                             "a channel axis (pass depth[..., 0])")
        if z.ndim == 2:
            z = z[None, None]
        elif z.ndim == 3:
            z = z[:, None]
        if z.ndim != 4 or z.shape[1] != 1:
            raise ValueError(f"depth: expected (H, W), (B, H, W) or (B, 1, H, W), found {tuple(np.shape(depth))}")
        b, _, h, w = z.shape
        K = _checked_K(K, (b, h, w))
        _check_depth(z)
        image = None if rgb is None else self._rgb(rgb, (b, h, w))
        if self.needs_rgb and image is None:
            raise ValueError(f"this {self.method.name} checkpoint reads the RGB image (head {self.head}); pass rgb=")
        prob, polyline = self.predict_normals(self.normals(z, K), image)
        mask = navigable(prob)  # the one decision rule of psvnet predict / evaluate
        if single:
            mask = mask[0]
            polyline = None if polyline is None else polyline[0]
        if as_numpy:
            return mask.cpu().numpy(), None if polyline is None else polyline.cpu().numpy()
        return mask, polyline

    @torch.no_grad()
    def predict_normals(self, normals: torch.Tensor, rgb: torch.Tensor | None = None
                        ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Steps 2-4 on normals already computed.

        Args:
            normals: (B, 3, H, W) SNE normals; rgb: (B, 3, H, W) float in [0, 1] or None.

        Returns:
            (B, H, W) float32 navigable probability at (H, W) (PSV-Net's polyline head: the hard rendered
            region, 0 / 1, as ``psvnet evaluate`` scores it) and the (B, T, 2) float32 polyline in (H, W)
            pixels (None for methods without one).
        """
        b, _, h, w = normals.shape
        top, bottom, left, right = crop_box(h, w, self.input_size, self.fit)
        size = self.input_size
        fed = normals[:, :, top:bottom, left:right].to(self.device)
        resize = resize_normals_cpu if fed.device.type == "cpu" else resize_normals_batch
        batch = {"normals": resize(fed, size).clamp_(-1.0, 1.0)}
        if rgb is not None:
            batch["rgb"] = area_resize(rgb[:, :, top:bottom, left:right].float().to(self.device), size)
        else:
            batch["rgb"] = batch["normals"].new_zeros((b, 3, *size))
        if self._session is not None:
            from psvnet.export.onnx import run_onnx

            pred = {"polyline": torch.from_numpy(run_onnx(self._session, self.method.net2_image(batch).numpy()))}
        else:
            pred = self.method.predict(batch, self.head)
        prob = torch.zeros((b, h, w), dtype=torch.float32, device=self.device)
        polyline = pred.get("polyline")
        if polyline is not None and self.method.renders_polyline:
            sx, sy = (right - left) / size[1], (bottom - top) / size[0]
            poly = polyline.double()
            poly = torch.stack([(poly[..., 0] + 0.5) * sx - 0.5, (poly[..., 1] + 0.5) * sy - 0.5], -1)
            region = self.method.render(poly, hard=True, size=(bottom - top, right - left))
            prob[:, top:bottom, left:right] = navigable(region).float()
            return prob, (poly + poly.new_tensor([left, top])).float()
        box = (bottom - top, right - left)
        prob[:, top:bottom, left:right] = F.interpolate(pred["prob"].float()[:, None], size=box, mode="bilinear",
                                                        align_corners=False)[:, 0]
        return prob, None

    def _rgb(self, rgb: Any, shape: tuple[int, int, int]) -> torch.Tensor:
        """numpy (H, W, 3) / (B, H, W, 3) or torch (3, H, W) / (B, 3, H, W), uint8 or float in [0, 1] (else a
        ValueError) -> (B, 3, H, W) float [0, 1]."""
        b, h, w = shape
        if torch.is_tensor(rgb):
            x = rgb.to(self.device)
            x = x[None] if x.ndim == 3 else x
        else:
            a = np.asarray(rgb)
            a = a[None] if a.ndim == 3 else a
            x = torch.from_numpy(np.ascontiguousarray(a.transpose(0, 3, 1, 2)) if a.ndim == 4 else a).to(self.device)
        if tuple(x.shape) != (b, 3, h, w):
            layout = "(B, 3, H, W)" if torch.is_tensor(rgb) else "(B, H, W, 3)"
            raise ValueError(f"rgb: expected {layout} matching the depth's batch and size {(b, h, w)}, "
                             f"got {tuple(np.shape(rgb))}")
        if x.dtype == torch.uint8:
            return x.float() / 255.0
        dtype = str(x.dtype).removeprefix("torch.")
        if not x.is_floating_point():
            raise ValueError(f"rgb: expected uint8 (0..255) or float in [0, 1], found dtype {dtype}")
        low, high = torch.stack([x.min(), x.max()]).float().tolist()
        if not 0.0 <= low <= high <= 1.0:  # NaN fails too
            raise ValueError(f"rgb: expected uint8 (0..255) or float in [0, 1], found {dtype} values in "
                             f"[{low:g}, {high:g}] (divide float 0..255 images by 255, or pass uint8)")
        return x.float()
