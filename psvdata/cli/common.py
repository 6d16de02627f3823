"""What the ``psvdata`` and ``psvnet`` commands share: a user error is one line on stderr with exit code 2
(never a traceback), and one way to find the parameters file.

Parameters (decision): without ``--params`` a command reads ``./params.yaml`` when it exists and
otherwise runs on the built-in defaults of its config dataclasses, which equal the repository's
``params.yaml`` (a test keeps them equal); ``--params PATH`` that does not exist is an error. Each
command states on stderr which parameters it used.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from psvdata.config import build_config, merge, read_params
from psvdata.errors import ConfigError, DataError
from psvdata.io import missing_reason

EXIT_USER_ERROR = 2
DEFAULT_PARAMS = Path("params.yaml")
F = TypeVar("F", bound=Callable[..., Any])
C = TypeVar("C")


class UserError(click.ClickException):
    """A bad input or option, reported as ``Error: <message>`` with exit code 2."""

    exit_code = EXIT_USER_ERROR


def user_errors(func: F) -> F:
    """Decorate a click command body: DataError, ConfigError and OSError (permissions, full disk...) become
    a :class:`UserError`. Put it directly above ``def`` (below the click decorators)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (DataError, ConfigError) as exc:
            raise UserError(str(exc)) from exc
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            raise UserError(f"{where}{exc.strerror or exc}") from exc

    return wrapper  # type: ignore[return-value]


def params_option(section: str) -> Callable[[F], F]:
    """The ``--params`` option (``params_path``: Path or None) of a command reading ``section``."""
    return click.option(
        "--params", "params_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
        help=f"parameters file, section {section} [default: ./params.yaml if present, else the built-in "
             "defaults, which equal the repository's params.yaml]")


def load_params(params_path: Path | None, *keys: str) -> dict[str, Any]:
    """Section ``keys`` of the parameters file (see the module docstring); says on stderr which file was used.

    Raises:
        ConfigError: ``params_path`` given but not an existing file, or a malformed file.
    """
    where = ".".join(keys)
    if params_path is not None and not params_path.is_file():
        raise ConfigError(f"--params {params_path}: expected an existing parameters file (YAML), found "
                          f"{missing_reason(params_path)}")
    path = DEFAULT_PARAMS if params_path is None else params_path
    if not path.is_file():
        click.echo(f"parameters: built-in defaults for {where} (no {path} in {Path.cwd()})", err=True)
        return {}
    click.echo(f"parameters: {path} [{where}]", err=True)
    return read_params(path, *keys)


def params_with_flags(params_path: Path | None, keys: tuple[str, ...], flags: dict[str, Any],
                      base: dict[str, Any] | None = None) -> dict[str, Any]:
    """Section ``keys`` of the parameters file (:func:`load_params`) over ``base``, then the CLI ``flags``
    that are set (not None): the one precedence every command uses."""
    return merge({**(base or {}), **load_params(params_path, *keys)}, flags)


def config_from_params(cls: type[C], params_path: Path | None, keys: tuple[str, ...], flags: dict[str, Any],
                       base: dict[str, Any] | None = None) -> C:
    """:func:`params_with_flags` as the typed config ``cls``; a ConfigError names the file and section."""
    return build_config(cls, params_with_flags(params_path, keys, flags, base),
                        where=f"{params_path or 'defaults'}:{'.'.join(keys)}")


def comma_list(text: str | None) -> list[str] | None:
    """``"um, umm,"`` -> ``["um", "umm"]`` (an option's comma-separated names); None when not given."""
    return [part.strip() for part in text.split(",") if part.strip()] if text else None


def comma_integers(text: str, hint: str) -> tuple[int, ...]:
    """``"0,1,2"`` -> (0, 1, 2) (an option's comma-separated integers, e.g. seeds); a click.BadParameter for
    the option ``hint`` otherwise."""
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError as exc:
        raise click.BadParameter(f"expected comma-separated integers, got {text!r}", param_hint=hint) from exc


def check_device(name: str) -> str:
    """``name`` when torch can run on it; ConfigError for a malformed name or CUDA where there is none."""
    import torch

    try:
        device = torch.device(name)
    except (RuntimeError, ValueError) as exc:
        raise ConfigError(f"--device {name}: expected a torch device (cpu, cuda, cuda:0), found {exc}") from exc
    if device.type == "cuda":
        if torch.version.cuda is None:
            raise ConfigError(f"--device {name}: expected a CUDA device, found a torch build without CUDA "
                              f"(torch {torch.__version__}); use --device cpu or install a CUDA build")
        count = torch.cuda.device_count()
        if count == 0 or (device.index or 0) >= count:
            raise ConfigError(f"--device {name}: expected a visible CUDA device, found {count}; "
                              "use --device cpu or check CUDA_VISIBLE_DEVICES")
    return name
