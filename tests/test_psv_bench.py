"""``psvnet bench`` runs end to end on tiny sizes and writes its JSON (timings are not asserted)."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from psvdata.bench import median_time
from psvnet.bench import BenchConfig, bench
from psvnet.cli import main


def test_bench_library_tiny() -> None:
    result = bench(BenchConfig(render_size=(48, 160), vertices=10, sizes=((48, 160),), train_size=(32, 96),
                               train_batch=2, repeats=1, warmup=0, methods=("psv",), threads=1,
                               params={"psv": {"vertices": 10}}, planner=False,
                               variants=(("psv", "PSV-Net E2", {"vertices": 10}),)))
    r = result["renderer"]
    assert r["polygon_s"] > 0 and r["triangles_s"] > 0 and r["naive_over_polygon"] > 0
    (row,) = result["inference"]
    assert row["size"] == "48x160" and row["fps"] > 0 and abs(row["fps"] * row["median_s"] - 1) < 1e-9
    assert set(result["train_step"]) == {"psv:net1", "psv:net2"}


def test_bench_cli_json(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(main, ["bench", "--json", str(out), "--repeats", "1", "--threads", "1", "--size",
                                       "48x160", "--method", "psv", "--no-naive", "--no-planner"])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert "naive_s" not in data["renderer"] and "renderer 384x1248" in result.output


def test_median_time_calls_the_function() -> None:
    calls = []
    assert median_time(lambda: calls.append(1), repeats=3, warmup=2) >= 0
    assert len(calls) == 5
