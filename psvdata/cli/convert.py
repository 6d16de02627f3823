"""``psvdata convert DATASET --root RAW --out PREPARED``: thin CLI over :func:`psvdata.convert.convert` (the
datasets: :mod:`psvdata.convert.registry`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click

from psvdata.cli.common import check_device, comma_list, params_option, params_with_flags, user_errors
from psvdata.convert.registry import DATASETS


@click.command()
@click.argument("dataset", type=click.Choice(DATASETS))
@click.option("--root", required=True, type=click.Path(path_type=Path), help="raw dataset tree")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="prepared folder to write")
@click.option("--jobs", type=int, help="worker processes (parallel over frames)")
@click.option("--on-error", type=click.Choice(["fail", "skip"]), help="stop at, or skip and record, a bad frame")
@params_option("convert.<dataset>")
@click.option("--categories", help="KITTI: comma-separated categories, e.g. um,umm")
@click.option("--depth-source", type=click.Choice(["velodyne", "depth_u16", "auto"]),
              help="KITTI depth source (auto: velodyne where a frame has a scan, else depth_u16)")
@click.option("--densify", type=click.Choice(["linear", "nearest", "none"]), help="KITTI scan densification")
@click.option("--test-fraction", type=float, help="KITTI: share of each category's frames in test")
@click.option("--split-seed", type=int, help="KITTI: seed of the train/test split")
@click.option("--include-testing/--no-include-testing", default=None, help="KITTI: convert testing as benchmark")
@click.option("--gt/--no-gt", "require_gt", default=None,
              help="ORFD / KITTI: every (KITTI: training) frame must have its GT (--no-gt: frames without one are "
                   "converted unlabelled, KITTI into train)")
@click.option("--unknown-labels", type=click.Choice(["error", "ignore"]),
              help="GT colours / ids outside the dataset's table: an error, or ignored (255)")
@click.option("--shard", "shard_spec", metavar="I/N",
              help="convert only shard I of N (every N-th frame) into OUT/shards/IIII-of-NNNN, e.g. one array task")
@click.option("--merge", "merge_shards", is_flag=True,
              help="gather the N shards of OUT/shards into OUT (its index and manifest)")
@click.option("--device", "device_name", metavar="DEVICE",
              help="SNE on a torch device (cuda, cuda:1; auto = cuda when present, else the CPU workers); "
                   "runs in this process (--jobs 1)")
@click.option("--quiet", is_flag=True, help="no progress bar")
@user_errors
def convert(dataset: str, root: Path, out: Path, jobs: int | None, on_error: str | None, params_path: Path | None,
            categories: str | None, depth_source: str | None, densify: str | None, test_fraction: float | None,
            split_seed: int | None, include_testing: bool | None, require_gt: bool | None,
            unknown_labels: str | None, shard_spec: str | None, merge_shards: bool, device_name: str | None,
            quiet: bool) -> None:
    """Convert a raw DATASET tree into the prepared layout (RGB, depth, SNE normals, labels, index).

    SIGINT / SIGTERM stop the workers and keep the finished frames (index.partial.csv); a rerun resumes.
    On many machines: run --shard I/N for I = 1..N with the same options (e.g. a SLURM array with
    I = $SLURM_ARRAY_TASK_ID + 1), then the same command with --merge instead of --shard.
    """
    from psvdata.convert import ConvertInterrupted, config_class, make_config
    from psvdata.convert import convert as run

    flags = {"jobs": jobs, "on_error": on_error, "depth_source": depth_source, "densify": densify,
             "test_fraction": test_fraction, "split_seed": split_seed, "include_testing": include_testing,
             "categories": comma_list(categories),
             "require_gt": require_gt, "unknown_labels": unknown_labels}
    if require_gt is not None and not _has_option(config_class(dataset), "require_gt"):
        with_gt = [d for d in DATASETS if _has_option(config_class(d), "require_gt")]
        raise click.UsageError(f"--gt/--no-gt applies to {' and '.join(with_gt)} only")
    if unknown_labels is not None and not _has_option(config_class(dataset), "unknown_labels"):
        raise click.UsageError(f"--unknown-labels does not apply to {dataset} (no ground truth)")
    shard = None
    if shard_spec is not None:
        parts = shard_spec.split("/")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise click.BadParameter(f"expected I/N with 1 <= I <= N, e.g. 3/10, got {shard_spec!r}",
                                     param_hint="--shard")
        shard = (int(parts[0]), int(parts[1]))
    config = make_config(dataset, params_with_flags(params_path, ("convert", dataset), flags))
    try:
        result = run(dataset, root, out, config, progress=not quiet, shard=shard, merge=merge_shards,
                     device=_device(device_name))
    except ConvertInterrupted as exc:
        click.echo(f"convert {dataset}: {exc}; the finished frames are listed in {out}/index.partial.csv, "
                   "rerun the same command to resume", err=True)
        raise SystemExit(128 + exc.signum) from None
    for item in result.skipped:
        click.echo(f"skipped {item['split']}/{item['frame']}: {item['error']}", err=True)
    click.echo(result.summary())


def _device(name: str | None) -> str | None:
    """``--device``: None (SNE in the CPU workers), a checked torch device, or for ``auto`` CUDA when present."""
    if name is None:
        return None
    if name == "auto":
        import torch

        return "cuda" if torch.cuda.is_available() else None
    return check_device(name)


def _has_option(config: type, name: str) -> bool:
    """True when the convert config dataclass ``config`` has the field ``name``."""
    return any(f.name == name for f in dataclasses.fields(config))
