"""``psvnet info``: print what a checkpoint records (thin CLI over :func:`psvnet.checkpoint.info`)."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.command()
@click.argument("checkpoint", type=click.Path(path_type=Path))
@click.option("--evals", type=click.Path(path_type=Path), default=Path("evals"), show_default=True,
              help="Folder searched for metrics.json files of psvnet evaluate that scored this checkpoint.")
@click.option("--json", "as_json", is_flag=True, help="Print the record as JSON.")
def info(checkpoint: Path, evals: Path, as_json: bool) -> None:
    """Method, config, prior, input size, data source, git revision, training and evaluation metrics."""
    from psvdata.errors import DataError
    from psvnet.checkpoint import format_info
    from psvnet.checkpoint import info as checkpoint_info
    from psvnet.cli import InputError

    try:
        record = checkpoint_info(checkpoint, evals)
    except DataError as exc:
        raise InputError(str(exc)) from exc
    click.echo(json.dumps(record, indent=2, default=str) if as_json else format_info(record))
