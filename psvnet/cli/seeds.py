"""``psvnet seeds``: thin CLI over :func:`psvnet.seeds.run_seeds`."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import comma_integers, user_errors


@click.command()
@click.option("--dataset", required=True, help="dataset of params.yaml `datasets` (kitti, cityscapes)")
@click.option("--methods", default="psv,psvx", show_default=True, help="comma-separated PSV-Net methods")
@click.option("--seeds", default="0,1,2", show_default=True, help="comma-separated training seeds")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="JSON of the tables (a .md beside it)")
@click.option("--runs", type=click.Path(file_okay=False, path_type=Path), default=Path("runs/seeds"),
              show_default=True, help="where the runs go (one folder per dataset, method and seed)")
@click.option("--cross", multiple=True, metavar="DATASET=PREPARED",
              help="also score Net-II on this dataset's test split (bottom crop; repeatable), "
                   "e.g. orfd=data/prepared/orfd")
@click.option("--params", "params_path", type=click.Path(dir_okay=False, exists=True, path_type=Path),
              default="params.yaml", show_default=True, help="parameters file (train, datasets)")
@user_errors
def seeds(dataset: str, methods: str, seeds: str, out: Path, runs: Path, cross: tuple[str, ...],
          params_path: Path) -> None:
    """Train the PSV-Net rows at 0 % labels under several seeds; paired bootstrap intervals on the test split."""
    from psvnet.seeds import run_seeds

    pairs = {}
    for item in cross:
        name, sep, prepared = item.partition("=")
        if not sep or not name or not prepared:
            raise click.BadParameter(f"expected DATASET=PREPARED, got {item!r}", param_hint="--cross")
        pairs[name] = prepared
    names = tuple(m for m in methods.split(",") if m)
    result = run_seeds(params_path, dataset, names, comma_integers(seeds, "--seeds"), out, runs / dataset, pairs)
    click.echo(f"seeds: {len(result['comparisons'])} comparisons on {dataset} -> {out} and {out.with_suffix('.md')}")
