"""Shared test fixtures: the real sample files of ../shared/data/real and torch thread limits."""

from __future__ import annotations

from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
REAL_DATA = PROJECT_ROOT.parent / "shared" / "data" / "real"


@pytest.fixture(scope="session")
def real_data() -> Path:
    """Root of the real sample files; the test is skipped when they are absent."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"real sample files not found at {REAL_DATA} (see the README's Tests section)")
    return REAL_DATA


@pytest.fixture(autouse=True, scope="session")
def _limit_threads() -> None:
    """Keep torch to the cores of the CI machine (2) so tests do not oversubscribe."""
    try:
        import torch
    except ImportError:  # pragma: no cover
        return
    torch.set_num_threads(2)
