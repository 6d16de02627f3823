"""Errors raised on bad user input: each names the file, what was expected and what was found."""

from __future__ import annotations

from pathlib import Path


class DataError(ValueError):
    """A raw or prepared file is missing, unreadable or has the wrong content.

    Args:
        path: the offending file or folder.
        expected: what the reader expected to find.
        found: what it found instead.
        hint: optional advice on how to fix it.
    """

    def __init__(self, path: str | Path, expected: str, found: str, hint: str = "") -> None:
        self.path = Path(path)
        self.expected = expected
        self.found = found
        self.hint = hint
        msg = f"{path}: expected {expected}, found {found}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)


class ConfigError(ValueError):
    """A configuration section has unknown keys, missing keys or values of the wrong type."""
