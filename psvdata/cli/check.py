"""``psvdata check DATASET RAW``: thin CLI over :func:`psvdata.check.check_raw`; exit 1 when anything is wrong."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import comma_list, params_option, params_with_flags, user_errors
from psvdata.convert.registry import DATASETS


@click.command()
@click.argument("dataset", type=click.Choice(DATASETS))
@click.argument("root", type=click.Path(path_type=Path))
@params_option("convert.<dataset> (decides what is checked)")
@click.option("--categories", help="KITTI: comma-separated categories, e.g. um,umm")
@click.option("--depth-source", type=click.Choice(["velodyne", "depth_u16"]), help="KITTI depth source")
@click.option("--include-testing/--no-include-testing", default=None, help="KITTI: check testing too")
@click.option("--gt/--no-gt", "require_gt", default=None, help="ORFD: require every frame's gt_image")
@click.option("--unknown-labels", type=click.Choice(["error", "ignore"]),
              help="GT colours / ids outside the dataset's table: an error, or ignored (255)")
@click.option("--quiet", is_flag=True, help="no progress bar")
@user_errors
def check(dataset: str, root: Path, params_path: Path | None, categories: str | None, depth_source: str | None,
          include_testing: bool | None, require_gt: bool | None, unknown_labels: str | None, quiet: bool) -> None:
    """Validate a raw DATASET tree at ROOT before converting it."""
    from psvdata.check import check_raw
    from psvdata.convert.registry import make_config

    flags = {"depth_source": depth_source, "include_testing": include_testing, "require_gt": require_gt,
             "unknown_labels": unknown_labels,
             "categories": comma_list(categories)}
    config = make_config(dataset, params_with_flags(params_path, ("convert", dataset), flags))
    report = check_raw(dataset, root, config, progress=not quiet)
    click.echo(report.format())
    if not report.ok:
        raise SystemExit(1)
