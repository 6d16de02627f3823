"""``psvnet`` command line: one subcommand per pipeline step (modules beside this file), each a thin
wrapper over a library function; they map one-to-one onto the stages of ``dvc.yaml``."""

from __future__ import annotations

import click

from psvdata.lazycli import LazyGroup
from psvnet import __version__

COMMANDS = {
    "train": "psvnet.cli.train:train",
    "predict": "psvnet.cli.predict:predict",
    "evaluate": "psvnet.cli.evaluate:evaluate",
    "report": "psvnet.cli.report:report",
    "plan": "psvnet.cli.plan:plan",
    "bench": "psvnet.cli.bench:bench",
    "export": "psvnet.cli.export:export",
    "info": "psvnet.cli.info:info",
    "departures": "psvnet.cli.departures:departures",
    "seeds": "psvnet.cli.seeds:seeds",
    "tune": "psvnet.cli.tune:tune",
}


@click.group(cls=LazyGroup, lazy_commands=COMMANDS)
@click.version_option(__version__, prog_name="psvnet")
def main() -> None:
    """Train, evaluate and report PSV-Net and its baselines; plan over predicted navigable space."""
