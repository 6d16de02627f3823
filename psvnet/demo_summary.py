"""Print where `make demo` left the figures and tables (run as ``python -m psvnet.demo_summary``)."""

from __future__ import annotations

import sys
from pathlib import Path


def summarise(reports: Path = Path("reports")) -> list[str]:
    """Lines naming every report file, grouped by folder; raises if the folder is missing."""
    if not reports.is_dir():
        raise FileNotFoundError(f"{reports}: no reports folder; did `dvc repro` finish?")
    files = sorted(p for p in reports.rglob("*") if p.is_file() and p.name != ".gitignore")
    return [f"  {p}" for p in files]


def main() -> int:
    lines = summarise()
    print(f"demo finished: {len(lines)} report files (start with reports/README.md)")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
