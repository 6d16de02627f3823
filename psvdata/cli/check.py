"""``psvdata check DATASET RAW``: thin CLI over :func:`psvdata.check.check_raw`; exit 1 when anything is wrong."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.readers import DATASETS


@click.command()
@click.argument("dataset", type=click.Choice(DATASETS))
@click.argument("root", type=click.Path(path_type=Path))
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(path_type=Path),
              help="parameters file; section convert.<dataset> decides what is checked")
@click.option("--categories", help="KITTI: comma-separated categories, e.g. um,umm")
@click.option("--depth-source", type=click.Choice(["velodyne", "depth_u16"]), help="KITTI depth source")
@click.option("--include-testing/--no-include-testing", default=None, help="KITTI: check testing too")
@click.option("--quiet", is_flag=True, help="no progress bar")
def check(dataset: str, root: Path, params_path: Path, categories: str | None, depth_source: str | None,
          include_testing: bool | None, quiet: bool) -> None:
    """Validate a raw DATASET tree at ROOT before converting it."""
    from psvdata.check import check_raw
    from psvdata.config import merge, read_params
    from psvdata.convert import make_config
    from psvdata.errors import ConfigError

    flags = {"depth_source": depth_source, "include_testing": include_testing,
             "categories": [c.strip() for c in categories.split(",") if c.strip()] if categories else None}
    try:
        config = make_config(dataset, merge(read_params(params_path, "convert", dataset), flags))
    except ConfigError as exc:
        raise click.ClickException(str(exc)) from exc
    report = check_raw(dataset, root, config, progress=not quiet)
    click.echo(report.format())
    if not report.ok:
        raise SystemExit(1)
