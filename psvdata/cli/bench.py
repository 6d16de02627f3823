"""``psvdata bench``: thin CLI over :func:`psvdata.bench.run_bench`."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import config_from_params, params_option, user_errors


@click.command()
@click.option("--repeats", "-n", type=int, default=None, help="Timed runs per measurement (median reported). [5]")
@click.option("--threads", type=int, default=None, help="Torch threads; 0 = all cores. [0]")
@click.option("--real", "real_root", type=click.Path(file_okay=False), default=None,
              help="Folder of the real sample files (default: ../shared/data/real; synthetic inputs if absent).")
@click.option("--no-baselines", is_flag=True, default=False, help="Skip the slow naive baselines.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), default=None, help="Also write the results here.")
@params_option("bench")
@user_errors
def bench(repeats: int | None, threads: int | None, real_root: str | None, no_baselines: bool,
          json_path: str | None, params_path: Path | None) -> None:
    """Time SNE (3 sizes), LiDAR projection, densification, whole KITTI / Cityscapes frames and convert --jobs 2."""
    from psvdata.bench import BenchConfig, format_table, machine_info, run_bench
    from psvdata.config import to_dict
    from psvdata.io import write_json

    overrides = {"repeats": repeats, "threads": threads, "real_root": real_root,
                 "baselines": False if no_baselines else None}
    config = config_from_params(BenchConfig, params_path, ("bench",), overrides)
    rows = run_bench(config, progress=True)
    info = machine_info(config)
    click.echo(format_table(rows))
    if json_path:
        write_json(json_path, {"machine": info, "config": to_dict(config), "results": [r.to_dict() for r in rows]})
    met = [r for r in rows if r.target_ms is not None]
    ok = sum(r.median_ms <= r.target_ms for r in met)
    click.echo(f"bench: {len(rows)} measurements, {ok}/{len(met)} targets met, {info['cpu_count']} cores, "
               f"{info['torch_threads']} torch threads, load {info['load_average_1min']:.1f}"
               + (f"; results in {json_path}" if json_path else ""))
