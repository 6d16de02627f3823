"""``psvdata convert DATASET --root RAW --out PREPARED``: thin CLI over :func:`psvdata.convert.convert`."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.readers import DATASETS


@click.command()
@click.argument("dataset", type=click.Choice(DATASETS))
@click.option("--root", required=True, type=click.Path(path_type=Path), help="raw dataset tree")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="prepared folder to write")
@click.option("--jobs", type=int, help="worker processes (parallel over frames)")
@click.option("--on-error", type=click.Choice(["fail", "skip"]), help="stop at, or skip and record, a bad frame")
@click.option("--params", "params_path", default="params.yaml", show_default=True, type=click.Path(path_type=Path),
              help="parameters file; section convert.<dataset> (absent file = defaults)")
@click.option("--categories", help="KITTI: comma-separated categories, e.g. um,umm")
@click.option("--depth-source", type=click.Choice(["velodyne", "depth_u16"]), help="KITTI depth source")
@click.option("--densify", type=click.Choice(["linear", "nearest", "none"]), help="KITTI scan densification")
@click.option("--test-fraction", type=float, help="KITTI: share of each category's frames in test")
@click.option("--split-seed", type=int, help="KITTI: seed of the train/test split")
@click.option("--include-testing/--no-include-testing", default=None, help="KITTI: convert testing as benchmark")
@click.option("--quiet", is_flag=True, help="no progress bar")
def convert(dataset: str, root: Path, out: Path, jobs: int | None, on_error: str | None, params_path: Path,
            categories: str | None, depth_source: str | None, densify: str | None, test_fraction: float | None,
            split_seed: int | None, include_testing: bool | None, quiet: bool) -> None:
    """Convert a raw DATASET tree into the prepared layout (RGB, depth, SNE normals, labels, index)."""
    from psvdata.config import merge, read_params
    from psvdata.convert import convert as run
    from psvdata.convert import make_config
    from psvdata.errors import ConfigError, DataError

    flags = {"jobs": jobs, "on_error": on_error, "depth_source": depth_source, "densify": densify,
             "test_fraction": test_fraction, "split_seed": split_seed, "include_testing": include_testing,
             "categories": [c.strip() for c in categories.split(",") if c.strip()] if categories else None}
    try:
        config = make_config(dataset, merge(read_params(params_path, "convert", dataset), flags))
        result = run(dataset, root, out, config, progress=not quiet)
    except (DataError, ConfigError) as exc:
        raise click.ClickException(str(exc)) from exc
    for item in result.skipped:
        click.echo(f"skipped {item['split']}/{item['frame']}: {item['error']}", err=True)
    click.echo(result.summary())
