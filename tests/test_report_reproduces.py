"""The committed report is what the committed evaluations make (issue 30 item 7).

``psvnet report`` is rerun here on the committed ``evals/`` (every ``metrics.json``, the seeds, tuning and
departures studies, ``speed.json``) and the committed route summaries, into a temporary folder, and its
``README.md`` must equal the committed ``reports/README.md`` line for line: every table, claim verdict,
interval and flag of the report is recomputed from the files it cites. The only inputs a clean clone lacks
are the data-flow figure's checkpoint and prepared frames and the qualitative examples' images (not in git);
the lines about those are the only ones left out of the comparison. A report edited by hand, a ``dvc repro``
committed without its report, or a change to the report code whose output was not regenerated fails here.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# lines about inputs a clean clone lacks: the data-flow figure's checkpoint, the qualitative examples' images
NOT_IN_GIT = ("data-flow", "dataflow", "Every expected evaluation was found",
              "The report renders what exists; these expected inputs were not found:", ": no examples",
              "examples: none saved")


def _compared(text: str) -> list[str]:
    return [line for line in text.splitlines()
            if line.strip() and line != "Notes:" and not any(w in line for w in NOT_IN_GIT)]


def test_the_committed_report_is_recomputed_from_the_committed_evaluations(tmp_path: Path) -> None:
    out = tmp_path / "reports"
    shutil.copytree(ROOT / "reports" / "planner_route", out / "planner_route",
                    ignore=shutil.ignore_patterns("*.gif"))
    result = subprocess.run([str(Path(sys.executable).with_name("psvnet")), "report", "--runs", "evals", "--out",
                             str(out), "--speed", "evals/speed.json"], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
    ours = _compared((out / "README.md").read_text())
    committed = _compared((ROOT / "reports" / "README.md").read_text())
    differing = [(a, b) for a, b in zip(ours, committed, strict=False) if a != b]
    assert len(ours) == len(committed) and not differing, differing[:3] or (len(ours), len(committed))
