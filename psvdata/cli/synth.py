"""``psvdata synth``: write a synthetic dataset in its real raw format (thin wrapper over psvdata.synth)."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import config_from_params, params_option, user_errors
from psvdata.errors import ConfigError
from psvdata.io import write_json
from psvdata.synth import DATASETS, generator
from psvdata.synth.render import saved_config


@click.command()
@click.argument("dataset", type=click.Choice(sorted(DATASETS)), required=False)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Raw dataset root to write.")
@click.option("--truth", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Separate folder for exact depth / normals / labels (optional).")
@click.option("--frames", type=int, default=None, help="Frames of the main split (per category for KITTI).")
@click.option("--seed", type=int, default=None, help="Random seed (output is a function of the seed only).")
@click.option("--jobs", type=int, default=None, help="Worker processes (does not change the output).")
@click.option("--width", type=int, default=None, help="Image width in pixels (intrinsics scale with it).")
@click.option("--height", type=int, default=None, help="Image height in pixels.")
@params_option("synth.<dataset>")
@click.option("--preview", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Instead of a dataset, write the README picture of synthetic frames to this PNG.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@user_errors
def synth(dataset: str | None, out: Path | None, truth: Path | None, frames: int | None, seed: int | None,
          jobs: int | None, width: int | None, height: int | None, params_path: Path | None, preview: Path | None,
          quiet: bool) -> None:
    """Generate a synthetic DATASET (kitti, cityscapes, orfd, indoor) under --out.

    Example: psvdata synth kitti --out data/raw/kitti --truth data/truth/kitti --frames 8 --seed 0 --jobs 2
    """
    if preview is not None:
        from psvdata.synth.preview import make_preview

        make_preview(preview, seed=seed or 0)
        click.echo(f"synth preview -> {preview}")
        return
    if dataset is None or out is None:
        raise click.UsageError("DATASET and --out are required (or give --preview PATH)")
    cls, run = generator(dataset)
    flags = {"frames": frames, "seed": seed, "jobs": jobs, "width": width, "height": height}
    try:
        cfg = config_from_params(cls, params_path, ("synth", dataset), flags)
    except (ConfigError, ValueError) as exc:
        raise click.BadParameter(str(exc)) from exc
    summary = run(cfg, out, truth, progress=not quiet)
    write_json(out / ".synth_config.json", {"dataset": dataset, "config": saved_config(cfg)})
    click.echo(summary.line())
