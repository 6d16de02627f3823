"""PSV-Net on the real sample frames: a qualitative figure and, where a frame has GT, its IoU.

``python -m psvnet.report.real_frames --prepared P [--prepared P2@bottom_crop] --checkpoint NAME=model.pt ...
--out DIR`` (``@bottom_crop``: feed that folder's frames as ``psvnet evaluate --fit bottom_crop`` does, the
decided handling of ORFD frames for KITTI-trained networks; default ``resize``)
scores every head of each checkpoint (trained on the synthetic demo data: a synthetic -> real transfer)
and the training-free references on every frame of the prepared folders (``psvdata convert`` of the real
trees in ``../shared/data/real``), at the label's resolution, exactly as ``psvnet evaluate`` does.

Outputs: ``DIR/real_frames.json`` ({frame: {row: {"iou", "navigable_share"}}}, ``iou`` None without GT) and
``DIR/real_frames.png`` (one row per frame: RGB, GT, then each row's mask).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
import numpy as np

from psvdata.cli.common import user_errors
from psvdata.io import write_json

REFERENCE_HEADS = ("prior", "geometric", "barrier")


def _rows(checkpoints: list[tuple[str, Path]]) -> list[tuple[str, Path, str]]:
    """(row name, checkpoint, head): the references of the first checkpoint, then Net-I / Net-II of each, the
    later ones with their own barrier cue (their config may bound it differently, e.g. by colour)."""
    rows = [(head, checkpoints[0][1], head) for head in REFERENCE_HEADS]
    for k, (name, path) in enumerate(checkpoints):
        rows += [(f"{name} {head}", path, head) for head in ("barrier",) * (k > 0) + ("net1", "net2")]
    return rows


def score_real_frames(prepared: list[tuple[Path, str]], checkpoints: list[tuple[str, Path]], out: Path
                      ) -> dict[str, Any]:
    """Predict every row on every frame; write the JSON and the figure (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from psvdata.layout import load_index
    from psvnet.checkpoint import load_method
    from psvnet.data import PreparedDataset
    from psvnet.metrics import confusion_counts, metrics_from_counts, navigable
    from psvnet.resample import at_original_size

    torch.set_num_threads(2)
    rows = _rows(checkpoints)
    methods = {path: load_method(path) for _, path, _ in rows}
    result: dict[str, Any] = {}
    panels: list[tuple[str, list[tuple[str, np.ndarray]]]] = []  # (frame key, [(title, image)])
    for root, fit in prepared:
        for split in sorted(set(load_index(root)["split"])):
            size = tuple(int(v) for v in next(iter(methods.values()))[1]["input_size"])
            data = PreparedDataset(root, split, size, fit=fit)
            for i, frame in enumerate(data.frames):
                batch = {k: v[None] for k, v in data[i].items()}
                shape = (int(frame.row["height"]), int(frame.row["width"]))
                label = frame.label() if frame.has_label else None
                masks = [("RGB", frame.rgb())]
                if label is not None:
                    masks.append(("GT", label == 1))
                scores = {}
                for name, path, head in rows:
                    method, ckpt = methods[path]
                    with torch.no_grad():
                        pred = method.predict(batch, head=head)
                    polyline = pred.get("polyline")
                    prob, _ = at_original_size(method, pred["prob"][0].float().numpy(),
                                               None if polyline is None else polyline[0].numpy(), shape,
                                               tuple(ckpt["input_size"]), fit)
                    mask = navigable(prob)
                    iou = None if label is None else float(metrics_from_counts(confusion_counts(mask, label))["iou"])
                    scores[name] = {"iou": iou, "navigable_share": float(mask.mean())}
                    masks.append((name, mask))
                key = f"{Path(root).name}/{split}/{frame.frame}"
                result[key] = scores
                panels.append((key, masks))
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "real_frames.json", result)
    cols = max(len(m) for _, m in panels)
    fig, axes = plt.subplots(len(panels), cols, figsize=(2.6 * cols, 1.1 * len(panels) + 0.4), squeeze=False)
    for r, (frame, masks) in enumerate(panels):
        for c in range(cols):
            ax = axes[r][c]
            ax.axis("off")
            if c < len(masks):
                title, image = masks[c]
                ax.imshow(image, cmap=None if image.ndim == 3 else "gray", vmin=0, vmax=1)
                iou = result[frame].get(title, {}).get("iou")
                ax.set_title(title + ("" if iou is None else f"\nIoU {iou:.3f}"), fontsize=6)
        axes[r][0].text(-0.05, 0.5, frame, transform=axes[r][0].transAxes, ha="right", va="center", fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "real_frames.png", dpi=110)
    plt.close(fig)
    return result


@click.command()
@click.option("--prepared", "prepared", multiple=True, required=True,
              help="prepared folder of real frames, optionally PATH@bottom_crop (repeatable)")
@click.option("--checkpoint", "checkpoints", multiple=True, required=True, help="NAME=path/to/model.pt (repeatable)")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True, help="output folder")
@user_errors
def main(prepared: tuple[str, ...], checkpoints: tuple[str, ...], out: Path) -> None:
    """Score PSV-Net checkpoints and the training-free references on real prepared frames."""
    folders = []
    for spec in prepared:
        path, _, fit = spec.partition("@")
        if not Path(path).is_dir() or fit not in ("", "resize", "bottom_crop"):
            raise click.BadParameter(f"expected an existing prepared folder, optionally @resize or @bottom_crop, got "
                                     f"{spec!r}", param_hint="--prepared")
        folders.append((Path(path), fit or "resize"))
    pairs = []
    for spec in checkpoints:
        name, sep, path = spec.partition("=")
        if not sep or not name or not Path(path).is_file():
            raise click.BadParameter(f"expected NAME=path/to/model.pt of an existing file, got {spec!r}",
                                     param_hint="--checkpoint")
        pairs.append((name, Path(path)))
    result = score_real_frames(folders, pairs, out)
    click.echo(f"real frames: {len(result)} frames -> {out / 'real_frames.json'} and {out / 'real_frames.png'}")


if __name__ == "__main__":
    main()
