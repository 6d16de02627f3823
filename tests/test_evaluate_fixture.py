"""Helpers for the evaluation and report tests: a tiny prepared folder written in the real layout and
a tiny deterministic fake Method (registered by the tests through monkeypatching the registry)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch import nn

from psvdata.io import write_json, write_npy, write_png, write_text
from psvdata.layout import INDEX_COLUMNS, INDEX_FILE, MANIFEST_FILE, frame_path
from psvnet import methods
from psvnet.checkpoint import save_checkpoint
from psvnet.methods.base import Method

# KITTI um_000000 calibration (P2, R0_rect, Tr_cam_to_road), from the real sample file.
KITTI_P2 = [[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791], [0.0, 0.0, 1.0, 0.002745884]]
KITTI_R0 = [[0.9999239, 0.00983776, -0.007445048], [-0.009869795, 0.9999421, -0.004278459],
            [0.007402527, 0.004351614, 0.9999631]]
KITTI_TR_CAM_TO_ROAD = [[0.9999570839814, -0.005508724949246, -0.007452906591504, 0.009610489538319],
                        [0.005425697507328, 0.9999234779341, -0.01111504746388, -1.59713440191],
                        [0.007513565886504, 0.01107413060494, 0.9999104059534, 0.278860629806]]


def scene(height: int, width: int, horizon: int, shift: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Normals (3, H, W) and label (H, W): ground (normal up, navigable) below ``horizon + shift``,
    a wall (normal towards the camera) above; the top row is ignore."""
    rows = np.arange(height)[:, None] >= horizon + shift
    ground = np.broadcast_to(rows, (height, width))
    normals = np.zeros((3, height, width), np.float32)
    normals[1][ground] = -1.0
    normals[2][~ground] = -1.0
    label = ground.astype(np.uint8)
    label[0] = 255
    return normals, label


def write_prepared(root: Path, *, n_test: int = 3, size: tuple[int, int] = (8, 12), kitti_calib: bool = False,
                   labelled: bool = True, split: str = "test") -> Path:
    """Write a tiny prepared folder (layout of psvdata.layout) with ``n_test`` frames in ``split``."""
    height, width = size
    rows = []
    for i in range(n_test):
        frame = f"f_{i:06d}"
        normals, label = scene(height, width, height // 2, shift=i % 2)
        rgb = np.zeros((height, width, 3), np.uint8)
        rgb[..., 0] = 40 * i
        rgb[label == 1] = (90, 90, 90)
        rgb[label != 1, 2] = 200
        write_png(root / frame_path(split, "rgb", frame), rgb)
        write_png(root / frame_path(split, "depth", frame), np.full((height, width), 2560, np.uint16))
        write_npy(root / frame_path(split, "normals", frame), normals)
        if labelled:
            write_png(root / frame_path(split, "label", frame), label)
        calib = {"K": [[10.0, 0, width / 2], [0, 10.0, height / 2], [0, 0, 1]]}
        if kitti_calib:
            calib.update(P2=KITTI_P2, R0_rect=KITTI_R0, Tr_cam_to_road=KITTI_TR_CAM_TO_ROAD)
        write_json(root / frame_path(split, "calib", frame), calib)
        row = {c: "" for c in INDEX_COLUMNS}
        row.update(frame=frame, split=split, category="um", sequence="s0", has_label=labelled, height=height,
                   width=width, fx=10.0, fy=10.0, cx=width / 2, cy=height / 2,
                   **{m: frame_path(split, m, frame) for m in ("rgb", "depth", "normals", "label", "calib")})
        if not labelled:
            row["label"] = ""
        rows.append(row)
    write_text(root / INDEX_FILE, pd.DataFrame(rows, columns=list(INDEX_COLUMNS)).to_csv(index=False))
    write_json(root / MANIFEST_FILE, {"counts": {split: n_test}})
    return root


class FakeMethod(Method):
    """Deterministic method: navigable probability = how much the normal points up (-n_y), clipped,
    with the leftmost ``round(drop * W)`` columns set to 0 (a controllable error).

    Head ``net2`` (default) returns that map and a horizontal polyline at mid-height; head ``net1``
    additionally zeroes the left third of the image (a worse sub-network, for ablation tests).
    """

    name = "fake"
    heads = ("net2", "net1")  # no default_head: evaluate records head None

    @dataclass(frozen=True)
    class Config:
        gain: float = 1.0
        drop: float = 0.0

    def __init__(self, config: Config, input_size: tuple[int, int], prior: np.ndarray | None = None) -> None:
        super().__init__(config, input_size, prior)
        self.gain = nn.Parameter(torch.tensor(float(config.gain)))

    @torch.no_grad()
    def predict(self, batch: dict[str, torch.Tensor], head: str | None = None) -> dict[str, torch.Tensor]:
        prob = (-batch["normals"][:, 1] * self.gain).clamp(0.0, 1.0)
        prob[..., : round(self.config.drop * prob.shape[-1])] = 0.0
        if head == "net1":
            prob = prob.clone()
            prob[..., : prob.shape[-1] // 3] = 0.0
        elif head not in (None, "net2"):
            raise ValueError(f"unknown head {head!r}")
        b, h, w = prob.shape
        xs = torch.linspace(0, w - 1, 5)
        poly = torch.stack([xs, torch.full_like(xs, (h - 1) / 2)], dim=1).expand(b, 5, 2)
        return {"prob": prob, "polyline": poly}


class OneHeadFake(FakeMethod):
    """FakeMethod with one head, as SNE-RoadSeg and OFF-Net: no ``--head`` is accepted."""

    heads = ()


def register_fake(monkeypatch, names: tuple[str, ...] = ("fake",)) -> None:
    """Register :class:`FakeMethod` under ``names`` (``monkeypatch`` is pytest's fixture); under a
    baseline's name (``sne``, ``off``) the one-head variant, so head checks behave as for the real one."""
    for name in names:
        fake = "OneHeadFake" if name in ("sne", "off") else "FakeMethod"
        monkeypatch.setitem(methods.METHODS, name, f"{__name__}:{fake}")


def write_checkpoint(path: Path, *, input_size: tuple[int, int] = (8, 12), dataset: str = "kitti",
                     label_fraction: float = 0.3, gain: float = 1.0, drop: float = 0.0, method: str = "fake",
                     prior: np.ndarray | None = None) -> Path:
    """Save a FakeMethod checkpoint in the format of psvnet.checkpoint (``method``: the registry name it
    is saved under; register FakeMethod under that name)."""
    model = FakeMethod(FakeMethod.Config(gain, drop), input_size)
    save_checkpoint(path, {
        "method": method, "method_params": {"gain": gain, "drop": drop}, "input_size": list(input_size),
        "prior": prior, "train_config": {}, "dataset": dataset, "label_fraction": label_fraction, "epoch": 1,
        "state_dict": model.state_dict(), "optimizers": [], "schedulers": [], "rng": None,
    })
    return path
