"""``psvnet evaluate``: score a checkpoint on one split of a prepared folder (see psvnet.evaluate)."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import check_device, config_from_params, params_option, user_errors
from psvdata.readers import DATASETS


@click.command()
@click.option("--checkpoint", required=True, type=click.Path(path_type=Path), help="model.pt of a training run.")
@click.option("--prepared", required=True, type=click.Path(path_type=Path), help="Prepared folder of the test data.")
@click.option("--dataset", required=True, type=click.Choice(DATASETS),
              help="The test dataset (checked against the prepared folder's manifest).")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="metrics.json to write.")
@click.option("--split", default=None, help="Split to score [evaluate.split: test].")
@click.option("--head", default=None,
              help="Sub-network (PSV-Net only: net2 default, net1 for the ablation, prior for the prior alone).")
@click.option("--fit", type=click.Choice(["resize", "bottom_crop"]), default=None,
              help="How frames meet the input size [evaluate.fit: resize]; bottom_crop for ORFD on KITTI models.")
@click.option("--threshold", type=float, default=None, help="Navigable when probability > this [0.5] (ties are not).")
@click.option("--batch-size", type=int, default=None, help="Frames per forward pass.")
@click.option("--examples", type=int, default=None, help="Save prediction examples for the first N frames.")
@click.option("--examples-dir", type=click.Path(path_type=Path), default=None,
              help="Where examples go [<out stem>_examples beside --out].")
@click.option("--kitti-bev/--no-kitti-bev", default=None, help="Also score in the bird's-eye view when calib allows.")
@click.option("--data-source", type=click.Choice(["synthetic", "real", "unknown"]), default=None,
              help="Which data produced the numbers (recorded for the report).")
@click.option("--diagnose/--no-diagnose", default=None,
              help="Add whether the prediction follows the scene (psvnet.diagnose) [evaluate.diagnose: true].")
@click.option("--device", default=None, help="torch device [cpu].")
@click.option("--truth", type=click.Path(path_type=Path), default=None,
              help="Score against psvdata synth's exact labels in this folder (data/truth/<dataset>), e.g. for "
                   "the synthetic INDOOR set whose prepared frames carry no labels.")
@params_option("evaluate")
@user_errors
def evaluate(checkpoint: Path, prepared: Path, dataset: str, out: Path, split: str | None, head: str | None,
             fit: str | None, threshold: float | None, batch_size: int | None, examples: int | None,
             examples_dir: Path | None, kitti_bev: bool | None, data_source: str | None, diagnose: bool | None,
             device: str | None, truth: Path | None, params_path: Path | None) -> None:
    """Score a checkpoint: metrics.json (+ per-image CSV, P/R CSV, prediction examples)."""
    from psvnet.evaluate import EvaluateConfig
    from psvnet.evaluate import evaluate as run_evaluate

    config = config_from_params(EvaluateConfig, params_path, ("evaluate",), {
        "split": split, "head": head, "fit": fit, "threshold": threshold, "batch_size": batch_size,
        "examples": examples, "kitti_bev": kitti_bev, "data_source": data_source, "diagnose": diagnose,
        "device": device,
    })
    check_device(config.device)
    run_evaluate(checkpoint, prepared, dataset, out, config, examples_dir=examples_dir, truth=truth)
