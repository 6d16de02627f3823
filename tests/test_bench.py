"""``psvdata bench``: the library function and the CLI, on tiny repeats (timings are not asserted)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from psvdata.bench import BenchConfig, _convert_runs, _loop_projection, _synthetic_scan, format_table, run_bench
from psvdata.cli import main
from psvdata.geometry import lidar_to_depth, velo_to_image_matrix
from psvdata.layout import load_index, load_manifest

NAMES = ["sne_1242x375", "sne_1280x720", "sne_2048x1024", "projection", "densify_linear", "densify_nearest",
         "kitti_frame", "cityscapes_frame", "synth_kitti_frame"]


def test_run_bench_synthetic_inputs(tmp_path):
    rows = run_bench(BenchConfig(repeats=1, threads=1, real_root=str(tmp_path), baselines=False, convert_frames=0))
    assert [r.name for r in rows] == NAMES
    assert all(r.median_ms > 0 and r.baseline_ms is None for r in rows)
    assert rows[0].size == "1242x375" and rows[1].size == "1280x720"
    assert rows[3].size == "120000 points" and "synthetic" in rows[3].source
    assert rows[6].size == "1242x375, 1 core" and "(no RGB)" in rows[6].source
    table = format_table(rows)
    assert "sne_1242x375" in table and "median ms" in table


def test_loop_baseline_agrees_with_vectorised_projection():
    points = _synthetic_scan(3000, seed=1)
    p2 = np.array([[721.5, 0, 609.6, 44.9], [0, 721.5, 172.9, 0.2], [0, 0, 1, 0.003]])
    tr = np.array([[0.0, -1, 0, 0], [0, 0, -1, -0.08], [1, 0, 0, -0.27]])
    fast = lidar_to_depth(points, p2, np.eye(3), tr, 375, 1242)
    assert fast.any()
    np.testing.assert_array_equal(_loop_projection(points, velo_to_image_matrix(p2, np.eye(3), tr), 375, 1242), fast)


def test_cli_bench_writes_json(tmp_path, real_data):
    out = tmp_path / "bench.json"
    (tmp_path / "none.yaml").write_text("bench:\n  convert_frames: 0\n")  # built-in defaults, no conversion runs
    result = CliRunner().invoke(main, ["bench", "-n", "1", "--threads", "1", "--no-baselines", "--real",
                                       str(real_data), "--json", str(out), "--params", str(tmp_path / "none.yaml")])
    assert result.exit_code == 0, result.output
    assert "bench: 9 measurements" in result.output and "targets met" in result.output
    data = json.loads(out.read_text())
    assert [r["name"] for r in data["results"]] == NAMES
    assert data["config"]["repeats"] == 1 and data["machine"]["torch_threads"] == 1
    assert data["machine"]["date_utc"].endswith("+00:00") and data["machine"]["numba"]
    assert "real depth_u16" in data["results"][0]["source"]


def test_cli_bench_reads_params_and_rejects_bad_values(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("bench:\n  repeats: 0\n")
    result = CliRunner().invoke(main, ["bench", "--params", str(params), "--real", str(tmp_path)])
    assert result.exit_code == 2 and "bench.repeats: expected an integer >= 1, got 0" in result.output
    params.write_text("bench:\n  repeatz: 2\n")
    result = CliRunner().invoke(main, ["bench", "--params", str(params)])
    assert result.exit_code == 2 and "unknown keys ['repeatz']" in result.output


def test_config_validation():
    with pytest.raises(ValueError, match="threads"):
        BenchConfig(threads=-1)


def test_convert_runs_convert_the_whole_synthetic_tree(tmp_path):
    _, jobs1 = _convert_runs(tmp_path, 1)
    for _ in range(2):  # a fresh prepared folder each time: the frame is written again
        jobs1()
        assert list(load_index(tmp_path / "prepared_kitti")["frame"]) == ["um_000000"]
        manifest = load_manifest(tmp_path / "prepared_kitti")
        assert manifest["run"]["jobs"] == 1 and manifest["status"] == "complete"
