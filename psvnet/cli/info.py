"""``psvnet info``: print what a checkpoint records (thin CLI over :func:`psvnet.checkpoint.info`)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from psvdata.cli.common import user_errors


@click.command()
@click.argument("checkpoint", type=click.Path(path_type=Path))
@click.option("--evals", type=click.Path(path_type=Path), default=Path("evals"), show_default=True,
              help="Folder searched for metrics.json files of psvnet evaluate that scored this checkpoint.")
@click.option("--json", "as_json", is_flag=True, help="Print the record as JSON.")
@user_errors
def info(checkpoint: Path, evals: Path, as_json: bool) -> None:
    """Method, config, prior, input size, data source, git revision, training and evaluation metrics."""
    from psvnet.checkpoint import format_info
    from psvnet.checkpoint import info as checkpoint_info

    record = checkpoint_info(checkpoint, evals)
    click.echo(json.dumps(record, indent=2, default=str) if as_json else format_info(record))
