"""The README picture ``docs/synthetic_frames.png``: synthetic frames of each dataset as
image | depth | normals | label (``psvdata synth --preview PATH``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from psvdata.io import atomic_path
from psvdata.labels import CITYSCAPES_LABELS
from psvdata.synth.cityscapes import CityscapesSynthConfig, make_cityscapes_frame
from psvdata.synth.indoor import IndoorSynthConfig, make_indoor_frame
from psvdata.synth.kitti import KittiSynthConfig, make_kitti_frame
from psvdata.synth.orfd import OrfdSynthConfig, make_orfd_frame


def preview_rows(seed: int = 0, scale: float = 1.0) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Rendered rows (title, RGB, depth m, normals (3, H, W), label RGB), images scaled by ``scale``."""
    def size(w: int, h: int) -> dict:
        return {"width": max(16, int(round(w * scale))), "height": max(16, int(round(h * scale)))}

    rows = []
    kitti = KittiSynthConfig(seed=seed, **size(1242, 375))
    for cat in ("um", "umm", "uu"):
        f = make_kitti_frame(kitti, "training", cat, 0)
        rows.append((f"KITTI road {cat} (GT: road / valid / not evaluated)", f.view.rgb, f.view.depth,
                     f.view.normals, f.gt_rgb))
    palette = np.zeros((256, 3), np.uint8)
    for lab in CITYSCAPES_LABELS:
        palette[lab.id] = lab.colour
    cs = CityscapesSynthConfig(seed=seed, **size(1024, 512))
    for city, seq in (("aachen", 0), ("bochum", 0)):
        _, _, view, ids, _, _ = make_cityscapes_frame(cs, "train", city, seq)
        rows.append(("Cityscapes (gtFine label ids)", view.rgb, view.depth, view.normals, palette[ids]))
    orfd = OrfdSynthConfig(seed=seed, **size(640, 360))
    for frame in (0, 2):
        f = make_orfd_frame(orfd, "training", "y0613_1242", frame)
        gt = np.repeat(f["gt"][..., None], 3, axis=2)
        rows.append(("ORFD (GT 255 track / 0 / 128 sky)", f["view"].rgb, f["view"].depth, f["view"].normals, gt))
    indoor = IndoorSynthConfig(seed=seed, **size(640, 480), fx=525.0 * scale)
    _, view, _, label = make_indoor_frame(indoor, "room_000", 0)
    colour = np.where(label[..., None] == 1, np.array([255, 0, 255], np.uint8), np.array([255, 0, 0], np.uint8))
    rows.append(("INDOOR (truth: floor)", view.rgb, view.depth, view.normals, colour.astype(np.uint8)))
    return rows


def make_preview(path: str | Path, seed: int = 0, scale: float = 1.0) -> Path:
    """Write the picture to ``path`` (PNG, atomically) and return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = preview_rows(seed, scale)
    fig, axes = plt.subplots(len(rows), 4, figsize=(16, 2.2 * len(rows)), squeeze=False,
                             gridspec_kw={"wspace": 0.02, "hspace": 0.25})
    for r, (title, rgb, depth, normals, label) in enumerate(rows):
        logz = np.where(depth > 0, np.log(np.maximum(depth, 1e-3)), np.nan)
        shown_normals = ((normals.transpose(1, 2, 0) + 1) / 2).clip(0, 1)
        panels = [(rgb, title), (logz, "depth (log Z, 1.5-80 m, sky blank)"),
                  (shown_normals, "exact normals (n+1)/2"), (label, "label")]
        for c, (img, name) in enumerate(panels):
            ax = axes[r, c]
            if c == 1:
                ax.imshow(img, cmap="magma_r", vmin=np.log(1.5), vmax=np.log(80.0), interpolation="nearest",
                          aspect="auto")
            else:
                ax.imshow(img, interpolation="nearest", aspect="auto")
            ax.set_title(name, fontsize=8)
            ax.set_axis_off()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=80, format="png", bbox_inches="tight")
    plt.close(fig)
    return path
