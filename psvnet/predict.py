"""``psvnet predict``: run a trained checkpoint on a prepared folder or an image folder.

Per frame it writes ``<frame>_mask.png`` (uint8 0 / 255 hard mask at the original image size),
``<frame>_overlay.png`` (RGB with the mask tinted magenta, the polyline drawn in yellow) and, for
methods that output a polyline (PSV-Net), ``<frame>_polyline.json`` with the vertex pixel
coordinates at the original size (pixel centres at integer coordinates, x right, y down).
PSV-Net's default head runs only E2 and renders the hard mask from the polyline at the original size;
other methods' probabilities are resized bilinearly to the original size and thresholded by
:func:`psvnet.metrics.navigable` (``p > 0.5``; ties are not navigable).

Inputs (decision): a prepared folder (``index.csv``; all frames, or one ``split``), or a folder of
plain images ``*.png|*.jpg``. Normals cannot be computed from a plain RGB image, so an image folder
is accepted only when the method needs no normals (PSV-Net with ``net2_input: rgb``) or when every
image ``<stem>.png`` has a partner ``normals/<stem>.npy`` (float32 (3, H, W), finite, as in a prepared
folder: :func:`psvdata.layout.read_normals`).

Reruns (decision): before anything else, the ``*_mask.png`` / ``*_overlay.png`` / ``*_polyline.json`` files of
an earlier run in ``out`` are removed (:func:`remove_outputs`), so a failed run leaves no earlier masks that
look like its result; other files in ``out`` stay. A run that fails part-way (a damaged frame, Ctrl-C) removes
the files it wrote, so no partial result is left either. A prepared index without frames is an error.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from psvdata.errors import DataError
from psvdata.io import read_png, write_json, write_png
from psvdata.labels import IGNORE, NAVIGABLE_COLOUR
from psvdata.layout import INDEX_FILE, read_normals
from psvnet.checkpoint import load_method
from psvnet.data import PreparedDataset
from psvnet.methods import METHODS, method_class
from psvnet.methods.base import Method
from psvnet.metrics import navigable
from psvnet.resample import at_original_size, crop_box, resize_normals

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


OUTPUT_SUFFIXES = ("_mask.png", "_overlay.png", "_polyline.json")


def remove_outputs(out: str | Path) -> list[Path]:
    """Remove the files an earlier ``predict`` wrote into the folder ``out`` (``<frame>_mask.png``,
    ``_overlay.png``, ``_polyline.json``; other files stay); returns them."""
    out = Path(out)
    if not out.is_dir():
        return []
    removed = sorted(p for p in out.iterdir() if p.name.endswith(OUTPUT_SUFFIXES) and p.is_file())
    for path in removed:
        path.unlink()
    return removed


def check_head(ckpt: dict, head: str | None, path: str | Path) -> None:
    """DataError naming the checkpoint when ``head`` is not one of its method's heads (None: the default)."""
    if head is None or ckpt["method"] not in METHODS:
        return
    heads = method_class(ckpt["method"]).heads
    if head not in heads:
        raise DataError(path, f"a head of method {ckpt['method']!r}: "
                        f"{', '.join(heads) if heads else 'none (leave --head out)'}", f"--head {head}")


@dataclass(frozen=True)
class PredictConfig:
    """Inference run (``psvnet predict``).

    Attributes:
        checkpoint: ``model.pt`` of ``psvnet train``.
        input: prepared folder or image folder.
        out: output folder.
        method: expected method name (error if the checkpoint holds another); None = any.
        split: prepared split to run (None = every frame of the index).
        batch: batch size; device: torch device.
        head: sub-network (PSV-Net: ``net2`` default, ``net1``).
        fit: how frames meet the network size (``resize`` or ``bottom_crop``, see psvnet.resample.crop_box).
        overlay: also write overlays.
    """

    checkpoint: str
    input: str
    out: str
    method: str | None = None
    split: str | None = None
    batch: int = 4
    device: str = "cpu"
    head: str | None = None
    fit: Literal["resize", "bottom_crop"] = "resize"
    overlay: bool = True


class ImageFolder(Dataset):
    """Plain images of a folder (sorted), resized to ``size``, with optional ``normals/<stem>.npy`` partners.

    Samples have the keys of :class:`psvnet.data.PreparedDataset` (``label`` all ignore) plus ``height``,
    ``width`` (original size).
    """

    def __init__(self, root: str | Path, size: tuple[int, int], needs: tuple[str, ...], fit: str = "resize") -> None:
        self.root = Path(root)
        self.size = size
        self.fit = fit
        self.paths = sorted(p for p in self.root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.paths:
            raise DataError(self.root, "a prepared folder (index.csv) or a folder of .png/.jpg images", "neither")
        self.with_normals = "normals" in needs
        if self.with_normals:
            missing = [p.name for p in self.paths if not (self.root / "normals" / f"{p.stem}.npy").is_file()]
            if missing:
                raise DataError(self.root / "normals", f"a normals partner normals/<stem>.npy for every image "
                                f"(the method reads {needs})", f"{len(missing)} missing, e.g. {missing[0]}",
                                "convert the data with `psvdata convert` and pass the prepared folder instead")

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        path = self.paths[i]
        rgb = read_png(path, mode="rgb")
        h0, w0 = rgb.shape[:2]
        h, w = self.size
        top, bottom, left, right = crop_box(h0, w0, self.size, self.fit)  # type: ignore[arg-type]
        small = cv2.resize(rgb[top:bottom, left:right], (w, h), interpolation=cv2.INTER_AREA)
        normals = np.zeros((3, h, w), np.float32)
        if self.with_normals:
            raw = read_normals(self.root / "normals" / f"{path.stem}.npy", (3, h0, w0))  # checked as prepared ones
            normals = np.clip(resize_normals(raw[:, top:bottom, left:right], (h, w)), -1, 1)
        return {
            "normals": torch.from_numpy(np.ascontiguousarray(normals, dtype=np.float32)),
            "rgb": torch.from_numpy(small.transpose(2, 0, 1).astype(np.float32) / 255.0),
            "label": torch.full((h, w), IGNORE, dtype=torch.int64), "has_label": torch.tensor(False),
            "index": torch.tensor(i), "height": torch.tensor(h0), "width": torch.tensor(w0),
        }

    def name(self, i: int) -> str:
        return self.paths[i].stem

    def original_rgb(self, i: int) -> np.ndarray:
        return read_png(self.paths[i], mode="rgb")


class _Prepared(Dataset):
    """A prepared split (or all splits) with the original sizes added to each sample."""

    def __init__(self, root: Path, split: str | None, size: tuple[int, int], fit: str) -> None:
        import pandas as pd

        from psvdata.layout import load_index

        splits = [split] if split is not None else list(pd.unique(load_index(root)["split"]))
        self.parts = [PreparedDataset(root, s, size, fit=fit, labelled=np.zeros(0, np.int64)) for s in splits]
        self.items = [(p, i) for p in self.parts for i in range(len(p))]
        if not self.items:  # an index without rows: nothing to predict is an error, as in train and evaluate
            raise DataError(root / INDEX_FILE, "frames to predict" + (f" in split {split!r}" if split else ""), "none")

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        part, i = self.items[k]
        sample = dict(part[i])
        row = part.frames[i].row
        sample.update(index=torch.tensor(k), height=torch.tensor(int(row["height"])),
                      width=torch.tensor(int(row["width"])))
        return sample

    def name(self, k: int) -> str:
        part, i = self.items[k]
        return part.frames[i].frame if len(self.parts) == 1 else f"{part.split}_{part.frames[i].frame}"

    def original_rgb(self, k: int) -> np.ndarray:
        part, i = self.items[k]
        return part.frames[i].rgb()


def overlay_image(rgb: np.ndarray, mask: np.ndarray, polyline: np.ndarray | None = None,
                  alpha: float = 0.45) -> np.ndarray:
    """(H, W, 3) uint8 RGB with the (H, W) bool mask tinted magenta (share ``alpha`` of the tint) and the
    (T, 2) polyline drawn in yellow."""
    out = rgb.astype(np.float32)
    tint = np.array(NAVIGABLE_COLOUR, np.float32)
    out[mask] = (1.0 - alpha) * out[mask] + alpha * tint
    out = out.astype(np.uint8)
    if polyline is not None:
        pts = np.round(polyline).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], False, (255, 255, 0), max(1, rgb.shape[0] // 200), cv2.LINE_AA)
    return out


def predict(config: PredictConfig) -> list[Path]:
    """Run the checkpoint over the input and write masks, overlays and polylines; returns the mask paths."""
    device = torch.device(config.device)
    remove_outputs(config.out)  # a failure below leaves no earlier masks looking current
    method, ckpt = load_method(config.checkpoint, map_location=device, expect_method=config.method)
    check_head(ckpt, config.head, config.checkpoint)
    size = tuple(ckpt["input_size"])
    source = Path(config.input)
    if not source.is_dir():
        raise DataError(source, "a prepared folder or an image folder", "no such folder")
    needs = method.required_inputs(config.head)
    if (source / INDEX_FILE).is_file():
        data: _Prepared | ImageFolder = _Prepared(source, config.split, size, config.fit)
    else:
        data = ImageFolder(source, size, needs, config.fit)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    loader = DataLoader(data, batch_size=config.batch, shuffle=False)
    try:
        written = _predict_batches(method, ckpt, data, loader, config, out, size, device)
    except BaseException:  # a damaged frame, Ctrl-C ...: no partial result (this run's files) is left
        remove_outputs(out)
        raise
    print(f"predict: {len(written)} frames of {source} with {ckpt['method']} -> {out}")
    return written


def _predict_batches(method: Method, ckpt: dict, data: _Prepared | ImageFolder, loader: DataLoader,
                     config: PredictConfig, out: Path, size: tuple[int, ...], device: torch.device) -> list[Path]:
    """Predict every batch of ``loader`` and write its files into ``out``; returns the mask paths."""
    written: list[Path] = []
    for batch in tqdm(loader, desc=f"predict {ckpt['method']}", unit="batch"):
        heights, widths, indices = batch.pop("height"), batch.pop("width"), batch["index"]
        result = method.predict({k: v.to(device) for k, v in batch.items()}, config.head)
        prob = result["prob"].float().cpu()
        polylines = result.get("polyline")
        for j in range(prob.shape[0]):
            k = int(indices[j])
            h0, w0 = int(heights[j]), int(widths[j])
            name = data.name(k)
            polyline = None if polylines is None else polylines[j].cpu().numpy()
            full, poly = at_original_size(method, prob[j].numpy(), polyline, (h0, w0), size, config.fit)
            mask = navigable(full)
            if poly is not None:
                write_json(out / f"{name}_polyline.json", {
                    "frame": name, "height": h0, "width": w0, "vertices": poly.round(3).tolist(),
                    "coordinates": "pixels of the original image; pixel centres at integer (x, y); x right, y down",
                })
            path = out / f"{name}_mask.png"
            write_png(path, mask.astype(np.uint8) * 255)
            if config.overlay:
                write_png(out / f"{name}_overlay.png", overlay_image(data.original_rgb(k), mask, poly))
            written.append(path)
    return written
