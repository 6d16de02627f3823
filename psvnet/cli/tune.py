"""``psvnet tune``: thin CLI over :func:`psvnet.tune.run_tuning`."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import user_errors


@click.command()
@click.option("--dataset", required=True, help="dataset of params.yaml `datasets` (kitti, cityscapes)")
@click.option("--methods", default="psv,psvx,sne,off", show_default=True, help="comma-separated methods")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="JSON of the tries and the choice (a .md beside it)")
@click.option("--runs", type=click.Path(file_okay=False, path_type=Path), default=Path("runs/tuning"),
              show_default=True, help="where the runs go")
@click.option("--seed", type=int, default=0, show_default=True, help="training seed of every try")
@click.option("--params", "params_path", type=click.Path(dir_okay=False, exists=True, path_type=Path),
              default="params.yaml", show_default=True, help="parameters file (train, datasets)")
@user_errors
def tune(dataset: str, methods: str, out: Path, runs: Path, seed: int, params_path: Path) -> None:
    """Train each method at its published learning rates x {1/3, 1, 3} at 30 % labels; choose on validation."""
    from psvnet.tune import run_tuning

    names = tuple(m.strip() for m in methods.split(",") if m.strip())
    result = run_tuning(params_path, dataset, names, out, runs / dataset, seed)
    chosen = ", ".join(f"{m} x{c['factor']:.3g}" for m, c in result["chosen"].items())
    click.echo(f"tune: {len(result['tries'])} tries on {dataset}; chosen {chosen} -> {out} and "
               f"{out.with_suffix('.md')}")
