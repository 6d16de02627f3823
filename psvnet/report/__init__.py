"""The paper's figures and tables from the metrics files of ``psvnet evaluate`` (see :mod:`.build`)."""

from __future__ import annotations

from psvnet.report.build import ReportConfig, expected_runs, report

__all__ = ["ReportConfig", "expected_runs", "report"]
