"""Every mIoU the README's results table quotes equals the committed evaluation it names (issue 30 item 7):
a ``dvc repro`` committed without updating the README, or a number typed by hand, fails here."""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROWS = {  # README row -> evals/<dataset>/<folder>/labels_<pct>/metrics.json
    "the prior alone": "prior", "paper row's cue: normals (no training)": "psv_barrier",
    "ours' cue: normals + colour (no training)": "psvx_barrier", "SNE-RoadSeg-18": "sne",
    "OFF-Net-b0": "off", "PSV-Net (paper)": "psv", "PSV-Net, ours": "psvx",
}
COLUMNS = [("kitti", pct) for pct in (0, 1, 30, 100)] + [("cityscapes", pct) for pct in (0, 1, 30, 100)]


def _results_table() -> list[list[str]]:
    lines = (ROOT / "README.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| | KITTI 0% |"))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split("|")])
    return rows


def test_the_results_table_quotes_the_committed_metrics() -> None:
    rows = _results_table()
    assert {row[0] for row in rows} == set(ROWS)
    checked = 0
    for row in rows:
        for (dataset, pct), cell in zip(COLUMNS, row[1:], strict=True):
            if cell in ("", "untrained"):
                continue
            path = ROOT / "evals" / dataset / ROWS[row[0]] / f"labels_{pct}" / "metrics.json"
            mean = json.loads(path.read_text())["per_image"]["iou"]["mean"]
            assert cell.split()[0] == f"{mean:.3f}", (row[0], dataset, pct, cell, path)
            checked += 1
    assert checked >= 20


TUNED = {"SNE-RoadSeg-18": "sne", "OFF-Net-b0": "off", "PSV-Net (paper)": "psv", "PSV-Net, ours": "psvx"}


def test_the_tuning_table_quotes_the_committed_tries() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| method | x1/3 | x1 | x3 | chosen |"))
    tables = {d: json.loads((ROOT / "evals" / "tuning" / f"{d}.json").read_text()) for d in ("kitti", "cityscapes")}
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[start + 2:start + 6]]
    assert {row[0] for row in rows} == set(TUNED)
    for row in rows:
        method = TUNED[row[0]]
        for factor, cell in zip((1 / 3, 1.0, 3.0), row[1:4], strict=True):
            quoted = [float(v) for v in cell.split(" / ")]
            found = [next(t["val_miou"] for t in tables[d]["tries"] if t["method"] == method
                          and abs(t["factor"] - factor) < 1e-9) for d in tables]
            assert [f"{v:.3f}" for v in found] == [f"{v:.3f}" for v in quoted], (row[0], factor)
        chosen = [tables[d]["chosen"][method]["factor"] for d in tables]
        assert row[4] == " / ".join("x1/3" if abs(f - 1 / 3) < 1e-9 else f"x{f:g}" for f in chosen)
