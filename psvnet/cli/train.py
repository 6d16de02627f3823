"""``psvnet train``: thin CLI over :func:`psvnet.train.train`."""

from __future__ import annotations

from pathlib import Path

import click
import yaml

from psvdata.cli.common import DEFAULT_PARAMS, UserError, check_device, load_params, params_option, user_errors


def parse_size(value: str | None) -> tuple[int, int] | None:
    """``"96x320"`` -> (96, 320) (H x W); None passes through."""
    if value is None:
        return None
    try:
        h, w = (int(v) for v in value.lower().split("x"))
    except ValueError as exc:
        raise click.BadParameter(f"expected HxW such as 96x320, got {value!r}") from exc
    return h, w


def parse_sets(values: tuple[str, ...]) -> dict:
    """``("key=value", ...)`` -> dict, values parsed as YAML (numbers, booleans, lists, null)."""
    out = {}
    for item in values:
        if "=" not in item:
            raise click.BadParameter(f"expected key=value, got {item!r}", param_hint="--set")
        key, value = item.split("=", 1)
        out[key.strip()] = yaml.safe_load(value)
    return out


def parse_labels(value: str | None) -> float | None:
    """``"0.01"`` or ``"1%"`` -> 0.01; None passes through."""
    if value is None:
        return None
    try:
        return float(value[:-1]) / 100.0 if value.endswith("%") else float(value)
    except ValueError as exc:
        raise click.BadParameter(f"expected a fraction such as 0.01 or a percentage such as 1%, got {value!r}",
                                 param_hint="--labels") from exc


@click.command()
@click.option("--prepared", help="prepared folder (psvdata convert --out)")
@click.option("--dataset", help="dataset name recorded with the run (kitti, cityscapes, ...)")
@click.option("--method", help="registered method: psv, sne, off")
@click.option("--labels", help="label fraction: 0, 0.01, 0.3, 1, or a percentage such as 1%")
@click.option("--prior", help="Net-I prior .npy (psvdata prior)")
@click.option("--split", help="split(s) of --prepared to train on, comma-separated, e.g. train,benchmark [train]")
@click.option("--out", help="run directory")
@click.option("--steps", type=int, help="budget in optimiser steps (clears an epochs budget)")
@click.option("--epochs", type=int, help="budget in epochs (clears a steps budget)")
@click.option("--batch-size", type=int)
@click.option("--input-size", help="network input HxW, e.g. 96x320")
@click.option("--seed", type=int)
@click.option("--label-seed", type=int)
@click.option("--device", help="cpu, cuda, cuda:0 ...")
@click.option("--num-workers", type=int)
@click.option("--select", type=click.Choice(["last", "best_val"]), help="weights kept: last or best validation IoU")
@click.option("--resume/--no-resume", default=None,
              help="continue an interrupted run from OUT/last.pt (refused when its settings or prior differ; "
                   "without last.pt it says so and starts afresh)")
@click.option("--set", "sets", multiple=True, help="method parameter override key=value (repeatable)")
@params_option("train (and datasets.<dataset>)")
@user_errors
def train(prepared: str | None, dataset: str | None, method: str | None, labels: str | None, prior: str | None,
          split: str | None, out: str | None, steps: int | None, epochs: int | None, batch_size: int | None,
          input_size: str | None, seed: int | None, label_seed: int | None, device: str | None, num_workers: int | None,
          select: str | None, resume: bool | None, sets: tuple[str, ...], params_path: Path | None) -> None:
    """Train a method on a prepared folder; writes OUT/{model.pt,last.pt,history.csv,config.json,live/}.

    Multi-process / multi-GPU: ``torchrun --nproc_per_node N $(which psvnet) train ...`` (DDP; gloo on
    CPU, nccl on CUDA; only rank 0 writes).
    """
    from psvnet.train import train as run_train
    from psvnet.train_config import load_train_config

    overrides = {"prepared": prepared, "dataset": dataset, "method": method, "labels": parse_labels(labels),
                 "prior": prior, "split": split, "out": out, "steps": steps, "epochs": epochs, "select": select,
                 "batch_size": batch_size, "input_size": parse_size(input_size),
                 "seed": seed, "label_seed": label_seed, "device": device, "num_workers": num_workers,
                 "resume": resume}
    load_params(params_path, "train")  # a missing --params is an error; says which file is used
    path = params_path if params_path is not None else DEFAULT_PARAMS if DEFAULT_PARAMS.is_file() else None
    config = load_train_config(path, overrides, parse_sets(sets))
    check_device(config.device)
    try:
        result = run_train(config)
    except FloatingPointError as exc:
        raise UserError(str(exc)) from exc
    click.echo(f"run written to {result.out} (trained: {result.trained})")
