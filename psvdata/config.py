"""Typed, explicit configuration: a stage reads its section of ``params.yaml`` into a frozen
dataclass, unknown keys are rejected, and the resolved config is saved next to the outputs."""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from psvdata.errors import ConfigError

T = TypeVar("T")


def read_params(path: str | Path = "params.yaml", *keys: str) -> dict[str, Any]:
    """Read ``params.yaml`` and return the nested section ``keys`` ({} when the file is absent)."""
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        data: Any = yaml.safe_load(path.read_text()) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: expected a YAML parameters file, found a parse error ({exc})") from exc
    for key in keys:
        if not isinstance(data, dict) or key not in data:
            return {}
        data = data[key]
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: section {'.'.join(keys)} must be a mapping, found {type(data).__name__}")
    return data


def build_config(cls: type[T], values: dict[str, Any], *, where: str = "config") -> T:
    """Build the frozen dataclass ``cls`` from ``values``; unknown keys and bad types are errors.

    Lists become tuples; nested dataclass fields are built recursively.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown}; allowed keys are {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in values.items():
        kwargs[name] = _coerce(hints[name], value, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``base`` updated with the entries of ``overrides`` that are not None (CLI flags)."""
    return {**base, **{k: v for k, v in overrides.items() if v is not None}}


def to_dict(config: Any) -> dict[str, Any]:
    """A frozen config dataclass as a plain dict (tuples as lists), for saving beside outputs."""
    def plain(value: Any) -> Any:
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        return value
    return {k: plain(v) for k, v in dataclasses.asdict(config).items()}


def _coerce(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, found {value!r}")
        return build_config(hint, value, where=where)  # type: ignore[arg-type]
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(arg, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"{where}: {value!r} matches none of {args}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, found {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, where) for v in value)
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, found {len(value)}")
        return tuple(_coerce(a, v, where) for a, v in zip(args, value, strict=True))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, found {value!r}")
        return dict(value)
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: expected one of {list(args)}, found {value!r}")
        return value
    if hint is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if hint is Any:
        return value
    if isinstance(hint, type) and not isinstance(value, hint):
        raise ConfigError(f"{where}: expected {hint.__name__}, found {value!r}")
    return value
