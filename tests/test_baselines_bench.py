"""The inference benchmark of the baselines (issue 5, item 6) runs and reports frames per second."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from psvnet.bench import BenchConfig, bench_inference, markdown_table
from psvnet.cli import main


def test_bench_rows_and_table() -> None:
    config = BenchConfig(sizes=((32, 64),), repeats=2, warmup=1,
                         variants=(("sne", "SNE-RoadSeg-18", {"depth": 18}), ("off", "OFF-Net-b0", {"variant": "b0"})))
    rows = bench_inference(config)
    assert [r["label"] for r in rows] == ["SNE-RoadSeg-18", "OFF-Net-b0"]
    for r in rows:
        assert r["size"] == "32x64" and r["fps"] > 0 and abs(r["fps"] * r["median_s"] - 1) < 1e-9
    assert round(rows[0]["params_m"], 1) == 28.4 and round(rows[1]["params_m"], 1) == 3.7
    table = markdown_table(rows + [{"method": "psv", "label": "PSV-Net E2", "size": "32x64", "error": "x"}])
    lines = table.splitlines()
    assert lines[0] == "| method | parameters (M) | fps at 32x64 |"
    assert lines[2].startswith("| SNE-RoadSeg-18 | 28.4 | ") and lines[4] == "| PSV-Net E2 | n/a | n/a |"


def test_bench_unknown_method_and_bad_size() -> None:
    with pytest.raises(ValueError, match="unknown method 'nosuch'"):
        bench_inference(BenchConfig(sizes=((32, 64),), variants=(("nosuch", "x", {}),)))
    result = CliRunner().invoke(main, ["bench", "--size", "192by624"])
    assert result.exit_code != 0 and "expected HxW" in result.output
