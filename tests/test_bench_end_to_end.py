"""``psvnet bench --end-to-end``: raw depth frame -> Predictor (SNE, E2, mask at label size); timings not asserted."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from psvnet.bench import BenchConfig, bench_end_to_end
from psvnet.cli import main

TINY = {"vertices": 10, "net2_base": 4, "gcn_hidden": 16, "gcn_blocks": 1}


def test_end_to_end_rows_and_stages(tmp_path: Path) -> None:
    config = BenchConfig(sizes=((48, 160), (32, 96)), repeats=1, warmup=0, threads=1, real_root=str(tmp_path),
                         variants=(("psv", "tiny", TINY), ("sne", "not PSV-Net", {"depth": 18})))
    rows = bench_end_to_end(config)
    assert [(r["label"], r["engine"], r["size"]) for r in rows] == [
        ("tiny", "torch", "48x160"), ("tiny", "onnxruntime", "48x160"), ("tiny", "torch", "32x96"),
        ("tiny", "onnxruntime", "32x96")]
    for row in rows:
        assert row["label_size"] == "375x1242" and row["input"] == "synthetic road"
        assert list(row["stages_ms"]) == ["sne", "network"] and min(row["stages_ms"].values()) > 0
        assert abs(row["fps"] * row["median_s"] - 1) < 1e-9


def test_cli_end_to_end_on_the_real_frame(tmp_path: Path, real_data: Path, monkeypatch) -> None:
    """The flags reach the config; only the end-to-end part runs (the other benchmarks are stubbed out)."""
    import psvnet.bench

    def only_end_to_end(config: BenchConfig) -> dict:
        assert config.end_to_end and config.real_root == str(real_data) and config.sizes == ((48, 160),)
        return {"renderer": {"size": [1, 1], "vertices": 1, "aux": 1, "polygon_s": 0.0, "triangles_s": 0.0},
                "inference": [], "train_step": {}, "end_to_end": bench_end_to_end(config)}

    monkeypatch.setattr(psvnet.bench, "bench", only_end_to_end)
    out = tmp_path / "speed.json"
    result = CliRunner().invoke(main, ["bench", "--json", str(out), "--repeats", "1", "--threads", "1", "--size",
                                       "48x160", "--method", "psv", "--end-to-end", "--real", str(real_data)])
    assert result.exit_code == 0, result.output
    rows = json.loads(out.read_text())["end_to_end"]
    assert [row["engine"] for row in rows] == ["torch", "onnxruntime"]
    assert all(row["input"] == "real depth_u16 um_000000" and row["size"] == "48x160" for row in rows)
    assert "end to end, PSV-Net E2 (demo profile), E2 in onnxruntime, at 48x160 (mask at 375x1242" in result.output
