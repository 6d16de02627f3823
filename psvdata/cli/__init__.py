"""``psvdata`` command line: one subcommand per pipeline step, each a thin wrapper over a library
function (the subcommand modules sit beside this file)."""

from __future__ import annotations

import click

from psvdata import __version__
from psvdata.lazycli import LazyGroup

COMMANDS = {
    "synth": "psvdata.cli.synth:synth",
    "convert": "psvdata.cli.convert:convert",
    "check": "psvdata.cli.check:check",
    "prior": "psvdata.cli.prior:prior",
    "bench": "psvdata.cli.bench:bench",
    "fidelity": "psvdata.cli.fidelity:fidelity",
}


@click.group(cls=LazyGroup, lazy_commands=COMMANDS)
@click.version_option(__version__, prog_name="psvdata")
def main() -> None:
    """Raw driving datasets -> PSV-Net inputs (depth, SNE normals, labels, priors)."""
