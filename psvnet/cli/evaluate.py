"""``psvnet evaluate``: score a checkpoint on one split of a prepared folder (see psvnet.evaluate)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.option("--checkpoint", required=True, type=click.Path(path_type=Path), help="model.pt of a training run.")
@click.option("--prepared", required=True, type=click.Path(path_type=Path), help="Prepared folder of the test data.")
@click.option("--dataset", required=True, help="Name of the test dataset (kitti, cityscapes, orfd, indoor).")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="metrics.json to write.")
@click.option("--split", default=None, help="Split to score [evaluate.split: test].")
@click.option("--head", default=None,
              help="Sub-network (PSV-Net: net2 default, net1 for the ablation, prior for the prior alone).")
@click.option("--fit", type=click.Choice(["resize", "bottom_crop"]), default=None,
              help="How frames meet the input size [evaluate.fit: resize]; bottom_crop for ORFD on KITTI models.")
@click.option("--threshold", type=float, default=None, help="Navigable when probability >= this [0.5].")
@click.option("--batch-size", type=int, default=None, help="Frames per forward pass.")
@click.option("--examples", type=int, default=None, help="Save prediction examples for the first N frames.")
@click.option("--examples-dir", type=click.Path(path_type=Path), default=None,
              help="Where examples go [<out stem>_examples beside --out].")
@click.option("--kitti-bev/--no-kitti-bev", default=None, help="Also score in the bird's-eye view when calib allows.")
@click.option("--data-source", type=click.Choice(["synthetic", "real", "unknown"]), default=None,
              help="Which data produced the numbers (recorded for the report).")
@click.option("--device", default=None, help="torch device [cpu].")
@click.option("--params", "params_path", type=click.Path(path_type=Path), default=Path("params.yaml"),
              show_default=True, help="params.yaml whose section `evaluate` gives the defaults.")
def evaluate(checkpoint: Path, prepared: Path, dataset: str, out: Path, split: str | None, head: str | None,
             fit: str | None, threshold: float | None, batch_size: int | None, examples: int | None,
             examples_dir: Path | None, kitti_bev: bool | None, data_source: str | None, device: str | None,
             params_path: Path) -> None:
    """Score a checkpoint: metrics.json (+ per-image CSV, P/R CSV, prediction examples)."""
    from psvdata.config import build_config, merge, read_params
    from psvnet.evaluate import EvaluateConfig
    from psvnet.evaluate import evaluate as run_evaluate

    values = merge(read_params(params_path, "evaluate"), {
        "split": split, "head": head, "fit": fit, "threshold": threshold, "batch_size": batch_size,
        "examples": examples, "kitti_bev": kitti_bev, "data_source": data_source, "device": device,
    })
    config = build_config(EvaluateConfig, values, where=f"{params_path}:evaluate")
    run_evaluate(checkpoint, prepared, dataset, out, config, examples_dir=examples_dir)
