"""``psvnet departures``: thin CLI over :func:`psvnet.departures.run_departures`."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import comma_integers, user_errors


@click.command()
@click.option("--dataset", required=True, help="dataset of params.yaml `datasets` (kitti, cityscapes)")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="JSON of the table (a .md beside it)")
@click.option("--runs", type=click.Path(file_okay=False, path_type=Path), default=Path("runs/departures"),
              show_default=True, help="where the runs go")
@click.option("--seeds", default="0", show_default=True, help="comma-separated seeds")
@click.option("--only", multiple=True, help="run only the departures whose name contains this (repeatable)")
@click.option("--transfer", type=click.Path(file_okay=False, exists=True, path_type=Path), default=None,
              help="kitti only: also score each run's Net-II on this prepared ORFD folder's train and val frames")
@click.option("--params", "params_path", type=click.Path(dir_okay=False, exists=True, path_type=Path),
              default="params.yaml", show_default=True, help="parameters file (train, datasets)")
@user_errors
def departures(dataset: str, out: Path, runs: Path, seeds: str, only: tuple[str, ...], transfer: Path | None,
               params_path: Path) -> None:
    """Train PSV-Net at 0 % labels with each departure from the paper undone, one at a time, and score it."""
    from psvnet.departures import run_departures

    result = run_departures(params_path, dataset, out, runs / dataset, comma_integers(seeds, "--seeds"), only,
                             transfer)
    click.echo(f"departures: {len(result['rows'])} settings on {dataset} -> {out} and {out.with_suffix('.md')}")
