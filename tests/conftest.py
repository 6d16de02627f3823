"""Shared test fixtures: the real sample files of ../shared/data/real, torch thread limits, and the order
that lets ``make test`` run on two pytest-xdist workers (``-n 2``) in about the time of its longest test.

Under xdist each of the two workers (and every process it starts: CLI and ``dvc repro`` subprocesses)
uses one thread, so the two workers share the CI machine's 2 cores without oversubscription.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

XDIST_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if XDIST_WORKER:
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[_var] = "1"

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
    """Keep torch to the cores of the CI machine (2), one per xdist worker, so tests do not oversubscribe."""
    try:
        import torch
    except ImportError:  # pragma: no cover
        return
    torch.set_num_threads(1 if XDIST_WORKER else 2)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Run the ``slow`` tests first: on two workers the longest one (the ``dvc repro`` of
    tests/test_pipeline.py) then overlaps everything else instead of starting last."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
