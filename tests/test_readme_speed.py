"""The speed tables (``docs/speed.md``, linked from the README) quote the committed ``make bench`` files
exactly (issue 13 item 6): a rerun of ``make bench`` that is committed without regenerating the tables fails
here."""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _speed_section() -> str:
    text = (ROOT / "docs" / "speed.md").read_text()
    return text[text.index("## Speed"):text.index("## End")]


def test_data_side_table_quotes_bench_data_json() -> None:
    section = _speed_section()
    data = json.loads((ROOT / "evals" / "bench_data.json").read_text())
    for row in data["results"]:
        assert f"| {row['median_ms']:.1f} ms |" in section, row["name"]
        if row["baseline_ms"] is not None:
            assert f"{row['baseline_ms']:.1f} ms ({row['speedup']:.1f}x)" in section, row["name"]
    assert data["machine"]["cpu"].split()[0] in section and data["machine"]["date_utc"][:10] in section


def test_model_side_table_quotes_bench_model_json() -> None:
    section = _speed_section()
    model = json.loads((ROOT / "evals" / "bench_model.json").read_text())
    for row in model["inference"] + model["end_to_end"]:  # "32.64 fps", or "1.30 / 0.29 fps" for two variants
        assert re.search(rf"(?<![\d.]){row['fps']:.2f}( fps| / )", section), (row["label"], row["size"])
    for row in model["onnx"]:
        if "demo" in row["label"]:
            assert f"{row['onnxruntime_fps']:.2f} vs {row['torch_fps']:.2f} fps" in section, row["size"]
