"""``psvnet report``: figures, tables and README from the metrics files (see psvnet.report)."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import config_from_params, params_option, user_errors


@click.command()
@click.option("--runs", "runs", multiple=True, required=True, type=click.Path(path_type=Path),
              help="A runs folder (searched recursively for metrics files) or a metrics.json; repeatable.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Reports folder to write.")
@click.option("--speed", type=click.Path(path_type=Path), default=None,
              help="`psvnet bench --json` output (optional; absence is reported).")
@click.option("--dataflow-checkpoint", type=click.Path(path_type=Path), default=None,
              help="PSV-Net model.pt for the data-flow figure.")
@click.option("--dataflow-prepared", type=click.Path(path_type=Path), default=None,
              help="Prepared folder holding the data-flow figure's frame.")
@click.option("--data-source", type=click.Choice(["synthetic", "real", "unknown"]), default=None,
              help="Which data produced the numbers [from the metrics files].")
@params_option("report")
@user_errors
def report(runs: tuple[Path, ...], out: Path, speed: Path | None, dataflow_checkpoint: Path | None,
           dataflow_prepared: Path | None, data_source: str | None, params_path: Path | None) -> None:
    """Write the paper's figures and tables, and reports/README.md, from evaluation metrics."""
    from psvnet.report import ReportConfig
    from psvnet.report import report as run_report

    if (dataflow_checkpoint is None) != (dataflow_prepared is None):
        raise click.UsageError("the data-flow figure needs both --dataflow-checkpoint and --dataflow-prepared")
    config = config_from_params(ReportConfig, params_path, ("report",), {"data_source": data_source})
    summary = run_report(list(runs), out, config, speed=speed, dataflow_checkpoint=dataflow_checkpoint,
                         dataflow_prepared=dataflow_prepared)
    for line in summary["missing"]:
        click.echo(f"missing: {line}", err=True)
