"""Every command of the README's ``bash`` blocks names a real make target, command and option.

Each ``make T`` must be a target of the Makefile; each ``psvdata`` / ``psvnet`` / ``python -m psvnet...`` line
must name a subcommand (or module) whose ``--help`` lists every ``--option`` the line uses. (Running them
needs the real downloads; the options are what a README goes stale on.)
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from psvdata.cli import main as psvdata_main
from psvnet.cli import main as psvnet_main

PROJECT_ROOT = Path(__file__).resolve().parents[1]
GROUPS = {"psvdata": psvdata_main, "psvnet": psvnet_main}


def readme_commands() -> list[list[str]]:
    """The README's bash lines (continuations joined, comments and variable assignments dropped), split."""
    text = (PROJECT_ROOT / "README.md").read_text()
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("#", 1)[0].strip()
            if line and not re.match(r"^[A-Z_]+=", line):
                commands.append(shlex.split(line))
    return commands


def _options(argv: list[str]) -> set[str]:
    return {a.split("=", 1)[0] for a in argv if a.startswith("--")}


def _help(command: click.Command, args: list[str]) -> str:
    result = CliRunner().invoke(command, [*args, "--help"])
    assert result.exit_code == 0, f"{args}: --help failed\n{result.output}"
    return result.output


def test_readme_has_the_three_make_targets_and_cli_lines() -> None:
    firsts = [argv[0] for argv in readme_commands()]
    assert firsts.count("make") >= 3 and "psvdata" in firsts and "python" in firsts


@pytest.mark.parametrize("argv", readme_commands(), ids=lambda argv: " ".join(argv[:3]))
def test_readme_command_names_real_targets_and_options(argv: list[str]) -> None:
    if argv[0] == "make":
        targets = re.findall(r"^([a-z][a-z-]*):", (PROJECT_ROOT / "Makefile").read_text(), flags=re.M)
        assert argv[1] in targets, f"make {argv[1]}: no such target in the Makefile ({targets})"
        return
    if argv[0] in GROUPS:
        output = _help(GROUPS[argv[0]], [argv[1]])
    elif argv[:2] == ["python", "-m"]:
        module = __import__(argv[2], fromlist=["main"])
        output = _help(module.main, [])
    else:
        pytest.fail(f"README command {' '.join(argv)!r}: not make, psvdata, psvnet or python -m")
    for option in _options(argv):
        assert option in output, f"{' '.join(argv)}: option {option} is not in its --help"
