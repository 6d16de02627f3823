"""``psvnet export onnx``: E2 as an ONNX graph, checked with onnxruntime against PyTorch (< 1e-3 px), and
the bench's onnxruntime timing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from click.testing import CliRunner
from test_evaluate_fixture import register_fake, write_checkpoint
from tinypsv import TINY, ground_depth, write_tiny_psv

import psvnet
from psvdata.errors import ConfigError
from psvnet.bench import BenchConfig, bench_onnx
from psvnet.checkpoint import load_method, save_checkpoint
from psvnet.cli import main
from psvnet.export.onnx import export_onnx, run_onnx

SIZE = (32, 96)
K = np.array([[200.0, 0.0, 125.0], [0.0, 200.0, 30.0], [0.0, 0.0, 1.0]])


def _normals(n: int, size: tuple[int, int]) -> np.ndarray:
    g = torch.Generator().manual_seed(1)
    return torch.nn.functional.normalize(torch.randn(n, 3, *size, generator=g), dim=1).numpy()


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    return write_tiny_psv(tmp_path_factory.mktemp("onnx") / "model.pt", SIZE)


def test_onnx_vertices_match_pytorch(tmp_path: Path, checkpoint: Path) -> None:
    result = export_onnx(checkpoint, tmp_path / "e2.onnx")
    assert result.size == SIZE and result.channels == 3 and result.vertices == 12
    assert result.max_error_px is not None and result.max_error_px < 1e-3
    method, _ = load_method(checkpoint)
    images = _normals(3, SIZE)  # another batch size than the traced one: the batch axis is dynamic
    with torch.no_grad():
        expected = method.net2(torch.from_numpy(images))[-1].numpy()
    got = run_onnx(tmp_path / "e2.onnx", images)
    assert got.shape == (3, 12, 2) and np.abs(got - expected).max() < 1e-3
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "e2.onnx")).metadata_props}
    assert meta["method"] == "psv" and meta["input_size"] == "32x96" and meta["net2_input"] == "normals"


def test_onnx_at_the_camera_size_matches_the_predictor(tmp_path: Path, checkpoint: Path) -> None:
    frame = (75, 250)
    result = CliRunner().invoke(main, ["export", "onnx", "--checkpoint", str(checkpoint), "--size", "75x250",
                                       "--out", str(tmp_path / "cam.onnx"), "--sne-out", str(tmp_path / "sne.onnx")])
    assert result.exit_code == 0, result.output
    assert "image (B, 3, 75, 250) -> polyline (B, 12, 2)" in result.output and "max vertex error" in result.output
    error = float(result.output.split("onnxruntime vs sne_normals max difference ")[1].split()[0])
    assert error < 1e-4
    predictor = psvnet.Predictor.from_checkpoint(checkpoint)
    depth = np.stack([ground_depth(frame, K), ground_depth(frame, K, height=1.0, far=12.0)])
    normals = predictor.normals(torch.from_numpy(depth)[:, None], K)
    _, expected = predictor.predict_normals(normals)
    got = run_onnx(tmp_path / "cam.onnx", normals.numpy())
    assert np.abs(got - expected.numpy()).max() < 1e-3


def test_onnx_export_rejects_methods_without_e2(tmp_path: Path, monkeypatch) -> None:
    register_fake(monkeypatch)
    path = write_checkpoint(tmp_path / "fake.pt")
    with pytest.raises(ConfigError, match="only PSV-Net"):
        export_onnx(path, tmp_path / "x.onnx")
    result = CliRunner().invoke(main, ["export", "onnx", "--checkpoint", str(path), "--out", str(tmp_path / "x.onnx")])
    assert result.exit_code == 2 and "only PSV-Net" in result.output and not (tmp_path / "x.onnx").exists()


def test_bench_reports_onnxruntime_beside_pytorch() -> None:
    (row,) = bench_onnx(BenchConfig(sizes=((32, 96),), repeats=2, warmup=1, threads=1,
                                    variants=(("psv", "PSV-Net E2", TINY), ("sne", "SNE", {}))))
    assert row["size"] == "32x96" and row["torch_fps"] > 0 and row["onnxruntime_fps"] > 0
    assert row["max_error_px"] < 1e-3


def test_sne_graph_matches_sne_normals_on_real_kitti_depth(tmp_path: Path, real_data: Path, checkpoint: Path) -> None:
    import cv2
    from test_geometry_normals import assert_equal_to_float32_round_off

    from psvdata.geometry.normals import sne_normals
    from psvdata.readers.kitti import read_kitti_calib
    from psvnet.export.onnx import SNEGraph, onnx_session

    testing = real_data / "kitti_road" / "testing"
    depth = cv2.imread(str(testing / "depth_u16" / "um_000000.png"), cv2.IMREAD_UNCHANGED).astype(np.float32) / 1000
    K_real = read_kitti_calib(testing / "calib" / "um_000000.txt").K
    depth = np.ascontiguousarray(depth[150:342, 300:924])  # a 192x624 window across the horizon (keeps it fast)
    K_real[0, 2] -= 300
    K_real[1, 2] -= 150
    intrinsics = np.array([[K_real[0, 0], K_real[1, 1], K_real[0, 2], K_real[1, 2]]], np.float32)
    reference = sne_normals(depth, K_real, horizon_mask=True)
    with torch.no_grad():
        traced = SNEGraph(True)(torch.from_numpy(depth)[None, None], torch.from_numpy(intrinsics))[0].numpy()
    # the transcription of the published torch ops vs the CPU kernel (angles by identities): float32 round-off
    assert_equal_to_float32_round_off(traced, reference)

    export_onnx(checkpoint, tmp_path / "e2.onnx", depth.shape, sne_out=tmp_path / "sne.onnx", check=False)
    normals = onnx_session(tmp_path / "sne.onnx").run(["normals"], {"depth": depth[None, None],
                                                                   "intrinsics": intrinsics})[0]
    invalid = (reference == np.array([0, 0, -1], np.float32)[:, None, None]).all(0)
    assert invalid.any() and np.array_equal((normals[0] == np.array([0, 0, -1])[:, None, None]).all(0), invalid)
    assert np.abs(normals[0] - reference).max() < 1e-4
    polyline = run_onnx(tmp_path / "e2.onnx", normals)[0]  # depth -> normals -> polyline, all in onnxruntime
    _, expected = psvnet.Predictor.from_checkpoint(checkpoint)(depth, K_real)
    assert np.abs(polyline - expected).max() < 1e-3


def test_a_learned_column_start_exports_and_matches_pytorch(tmp_path: Path) -> None:
    path = write_tiny_psv(tmp_path / "columns.pt", SIZE, params={"net2_init": "columns"})
    method, record = load_method(path)
    torch.manual_seed(3)
    torch.nn.init.normal_(method.net2.column_start.score.weight, std=0.5)  # a score map that varies per frame
    record["state_dict"] = method.state_dict()
    save_checkpoint(path, record)
    result = export_onnx(path, tmp_path / "columns.onnx")
    assert result.max_error_px is not None and result.max_error_px < 1e-3
    images = _normals(3, SIZE)
    with torch.no_grad():
        expected = method.net2(torch.from_numpy(images))[-1].numpy()
    assert np.abs(expected[0] - expected[1]).max() > 0.01  # the start differs between frames
    assert np.abs(run_onnx(tmp_path / "columns.onnx", images) - expected).max() < 1e-3
