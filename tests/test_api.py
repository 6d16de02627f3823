"""psvnet.Predictor (depth + K in, mask + polyline out), psvnet.planner.plan, and the "own camera" path:
a TUM RGB-D frame (640x480, depth uint16 / 5000) in the INDOOR layout through check, convert and the API."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from tinypsv import ground_depth, write_tiny_psv

import psvnet
from psvdata.check import check_raw
from psvdata.convert import convert
from psvdata.geometry.normals import sne_normals
from psvdata.io import read_png_u16
from psvnet.checkpoint import load_method
from psvnet.planner import Goal, GroundCamera, Planner, PlannerConfig, plan
from psvnet.resample import render_original, resize_normals

SIZE = (32, 96)
FRAME = (75, 250)
K = np.array([[200.0, 0.0, 125.0], [0.0, 200.0, 30.0], [0.0, 0.0, 1.0]])
# TUM RGB-D freiburg1 colour intrinsics and depth encoding (vision.in.tum.de/data/datasets/rgbd-dataset)
TUM_K = {"fx": 517.3, "fy": 516.5, "cx": 318.6, "cy": 255.3}
TUM_DEPTH_SCALE = 5000.0
TUM_SIZE = (480, 640)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    return write_tiny_psv(tmp_path_factory.mktemp("api") / "model.pt", SIZE)


def _reference(path: Path, depth: np.ndarray, horizon_mask: bool) -> tuple[np.ndarray, np.ndarray]:
    """What psvnet predict does for one frame: SNE at full size, measured-normals resize, E2, render at full size."""
    method, _ = load_method(path)
    normals = sne_normals(depth, K, horizon_mask=horizon_mask)
    small = resize_normals(normals, SIZE)
    batch = {"normals": torch.from_numpy(np.clip(small, -1, 1))[None],
             "rgb": torch.zeros(1, 3, *SIZE)}
    polyline = method.predict(batch)["polyline"][0].numpy()
    return render_original(method, polyline, depth.shape, SIZE, "resize")


def test_predictor_equals_the_predict_path(checkpoint: Path) -> None:
    depth = ground_depth(FRAME, K)
    depth[40:46, 100:120] = 0.0  # a hole: SNE marks it invalid
    predictor = psvnet.Predictor.from_checkpoint(checkpoint)
    assert predictor.horizon_mask  # a KITTI checkpoint: the horizon mask of psvdata convert
    mask, polyline = predictor(depth, K)
    ref_mask, ref_poly = _reference(checkpoint, depth, horizon_mask=True)
    assert mask.shape == FRAME and mask.dtype == bool and polyline.shape == (12, 2)
    assert np.abs(polyline - ref_poly).max() < 1e-4
    assert (mask != ref_mask).sum() == 0


# a frame's temporaries (five 8 MiB arrays) per iteration; prints the median minor page faults of the later ones
_FAULTS_SCRIPT = """
import resource, statistics, sys
import numpy as np
from psvdata.memory import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
faults = []
for _ in range(8):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    arrays = [np.ones(1 << 20) for _ in range(5)]  # five 8 MiB arrays live at once, as a frame's temporaries
    del arrays
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(int(statistics.median(faults[3:])))
"""


def test_keep_freed_memory_stops_the_per_frame_page_faults() -> None:
    """glibc's default hands a frame's large temporaries back to the kernel and faults them in again the
    next frame (about 2,000 faults per frame of this workload); after
    :func:`psvdata.memory.keep_freed_memory` (what psvdata convert and a CPU Predictor call) the freed memory
    is reused: no faults once warm. Separate processes: the setting is process-wide."""
    def faults(mode: str) -> int:
        out = subprocess.run([sys.executable, "-c", _FAULTS_SCRIPT, mode], capture_output=True, text=True, check=True)
        return int(out.stdout.strip())

    assert faults("keep") < 50
    assert faults("default") > 200  # the behaviour it removes (so this test can fail)


def test_predictor_batches_numpy_and_torch(checkpoint: Path) -> None:
    predictor = psvnet.Predictor.from_checkpoint(checkpoint)
    flat, tilted = ground_depth(FRAME, K), ground_depth(FRAME, K, height=1.0, far=12.0)
    single = [predictor(d, K) for d in (flat, tilted)]
    masks, polys = predictor(np.stack([flat, tilted]), np.stack([K, K]))
    assert masks.shape == (2, *FRAME) and polys.shape == (2, 12, 2)
    for i, (m, p) in enumerate(single):
        assert np.abs(polys[i] - p).max() < 1e-4 and (masks[i] != m).sum() == 0
    t_mask, t_poly = predictor(torch.from_numpy(np.stack([flat, tilted]))[:, None], torch.from_numpy(K))
    assert torch.is_tensor(t_mask) and t_mask.dtype == torch.bool and tuple(t_mask.shape) == (2, *FRAME)
    assert np.abs(t_poly.numpy() - polys).max() < 1e-4
    with pytest.raises(ValueError, match="depth: expected"):
        predictor(np.zeros((1, 1, 1, *FRAME), np.float32), K)


def test_onnxruntime_engine_equals_pytorch(checkpoint: Path, tmp_path: Path) -> None:
    """``engine="onnxruntime"`` runs E2 from the exported graph: the same vertices to 1e-4 px and the same masks,
    for a batch of normals and for an E2 that reads RGB and normals (the graph's 6 channels in E2's order)."""
    flat, tilted = ground_depth(FRAME, K), ground_depth(FRAME, K, height=1.0, far=12.0)
    depths, ks = np.stack([flat, tilted]), np.stack([K, K])
    reference = psvnet.Predictor.from_checkpoint(checkpoint)(depths, ks)
    onnx = psvnet.Predictor.from_checkpoint(checkpoint, engine="onnxruntime")
    assert onnx.engine == "onnxruntime"
    masks, polys = onnx(depths, ks)
    assert np.abs(polys - reference[1]).max() < 1e-4 and (masks != reference[0]).sum() == 0

    def no_pytorch_e2(*_args):
        raise AssertionError("the onnxruntime engine ran PyTorch's E2")

    onnx.method.net2.forward = no_pytorch_e2
    assert np.array_equal(onnx(depths, ks)[1], polys)
    both = write_tiny_psv(tmp_path / "both.pt", SIZE, params={"net2_input": "both"})
    rgb = np.random.default_rng(1).integers(0, 255, (*FRAME, 3), dtype=np.uint8)
    ours = psvnet.Predictor.from_checkpoint(both, engine="onnxruntime")(flat, K, rgb)
    theirs = psvnet.Predictor.from_checkpoint(both)(flat, K, rgb)
    assert np.abs(ours[1] - theirs[1]).max() < 1e-4 and (ours[0] != theirs[0]).sum() == 0
    with pytest.raises(ValueError, match="engine 'onnxruntime' runs PSV-Net's E2"):
        psvnet.Predictor.from_checkpoint(checkpoint, head="net1", engine="onnxruntime")
    with pytest.raises(ValueError, match="engine must be"):
        psvnet.Predictor.from_checkpoint(checkpoint, engine="tensorrt")


def test_predictor_bottom_crop_and_rgb_inputs(tmp_path: Path) -> None:
    path = write_tiny_psv(tmp_path / "rgb.pt", SIZE, dataset="indoor", params={"net2_input": "rgb"})
    predictor = psvnet.Predictor.from_checkpoint(path, fit="bottom_crop")
    assert not predictor.horizon_mask
    depth = ground_depth((120, 200), K)
    with pytest.raises(ValueError, match="pass rgb="):
        predictor(depth, K)
    rgb = np.random.default_rng(0).integers(0, 255, (120, 200, 3), dtype=np.uint8)
    mask, polyline = predictor(depth, K, rgb)
    band = round(200 * SIZE[0] / SIZE[1])  # the fed bottom band of the network's aspect ratio
    assert not mask[: 120 - band].any() and mask[120 - band:].any()
    assert polyline[:, 1].min() >= 120 - band - 0.5 - 1e-6
    as_tensor, _ = predictor(torch.from_numpy(depth), K, torch.from_numpy(rgb.transpose(2, 0, 1).copy()))
    assert (as_tensor.numpy() == mask).all()
    with pytest.raises(ValueError, match="rgb: expected"):
        predictor(depth, K, rgb[:, :-1])


def test_plan_convenience_matches_the_planner() -> None:
    camera = GroundCamera.from_height_pitch(K, 1.6, 0.0, FRAME)
    mask = np.zeros(FRAME, bool)
    mask[35:, 60:190] = True
    result = plan(mask, camera, 10.0)
    expected = Planner(PlannerConfig(), camera).plan(mask, Goal(heading_deg=10.0))
    assert result.index == expected.index and np.array_equal(result.cost, expected.cost)
    half = cv2.resize(mask.astype(np.uint8), (125, 38), interpolation=cv2.INTER_NEAREST)
    small = plan(torch.from_numpy(half), camera, Goal(heading_deg=10.0))  # camera resized to the mask
    assert small.feasible and small.feasible_mask.shape == expected.feasible_mask.shape
    with pytest.raises(ValueError, match="mask"):
        plan(np.zeros((2, *FRAME)), camera)


def _write_tum_sequence(root: Path, camera: dict | None = None) -> Path:
    """One frame of the TUM RGB-D format (640x480 RGB, 16-bit depth / 5000) in the INDOOR layout."""
    seq = root / "fr1_floor"
    (seq / "rgb").mkdir(parents=True)
    (seq / "depth").mkdir()
    K_tum = np.array([[TUM_K["fx"], 0, TUM_K["cx"]], [0, TUM_K["fy"], TUM_K["cy"]], [0, 0, 1.0]])
    depth_m = ground_depth(TUM_SIZE, K_tum, height=0.8, far=4.0)  # a floor before a wall 4 m away
    depth_m[:, :40] = 0.0  # no return at the left border, as a Kinect often has
    cv2.imwrite(str(seq / "depth" / "1305031102.160407.png"), np.round(depth_m * TUM_DEPTH_SCALE).astype(np.uint16))
    rgb = np.random.default_rng(0).integers(0, 255, (*TUM_SIZE, 3), dtype=np.uint8)
    cv2.imwrite(str(seq / "rgb" / "1305031102.160407.png"), rgb)
    info = {**TUM_K, "depth_scale": TUM_DEPTH_SCALE} if camera is None else camera
    (seq / "camera.json").write_text(json.dumps(info))
    return root


def test_own_camera_tum_frame_through_check_convert_and_predictor(tmp_path: Path, checkpoint: Path) -> None:
    raw = _write_tum_sequence(tmp_path / "raw")
    report = check_raw("indoor", raw, progress=False)
    assert report.ok and report.frames == 1, report.format()
    convert("indoor", raw, tmp_path / "prepared", progress=False)
    stored = read_png_u16(raw / "fr1_floor" / "depth" / "1305031102.160407.png")
    prepared = read_png_u16(tmp_path / "prepared" / "train" / "depth" / "fr1_floor_1305031102.160407.png")
    # prepared depth is metres * 256 (psvdata.layout); TUM stores metres * 5000
    assert np.abs(prepared / 256.0 - stored / TUM_DEPTH_SCALE).max() < 1 / 256
    depth = stored.astype(np.float32) / TUM_DEPTH_SCALE
    K_tum = np.array([[TUM_K["fx"], 0, TUM_K["cx"]], [0, TUM_K["fy"], TUM_K["cy"]], [0, 0, 1.0]])
    mask, polyline = psvnet.Predictor.from_checkpoint(checkpoint, horizon_mask=False)(depth, K_tum)
    assert mask.shape == TUM_SIZE and polyline.shape == (12, 2)
    assert (polyline[:, 0].min() < 0) and (polyline[:, 0].max() > TUM_SIZE[1] - 1)  # border to border


@pytest.mark.parametrize("camera, field", [
    ({**TUM_K}, "depth_scale"),
    ({**TUM_K, "depth_scale": 0}, "depth_scale"),
    ({"fx": 517.3, "fy": 516.5, "cx": 318.6, "depth_scale": 5000.0}, "cy"),
])
def test_own_camera_check_names_the_bad_field(tmp_path: Path, camera: dict, field: str) -> None:
    report = check_raw("indoor", _write_tum_sequence(tmp_path / "raw", camera), progress=False)
    assert not report.ok
    assert any("camera.json" in p.message and repr(field) in p.message for p in report.problems), report.format()


def test_usage_example_runs(tmp_path: Path, checkpoint: Path, capsys) -> None:
    """docs/usage.md's ten-line example, on a tiny prepared folder instead of the demo's."""
    from prepared_fixture import write_tiny_prepared

    text = (Path(__file__).resolve().parents[1] / "docs" / "usage.md").read_text()
    example = text.split("```python\n", 1)[1].split("```", 1)[0]
    prepared = write_tiny_prepared(tmp_path / "prepared", n_train=1, n_test=1)
    example = (example.replace("runs/kitti/psv/labels_0/model.pt", str(checkpoint))
               .replace("data/prepared/kitti", str(prepared)))
    exec(compile(example, "docs/usage.md", "exec"), {})
    assert capsys.readouterr().out.split()[1] in ("True", "False")


def test_own_camera_check_names_an_unregistered_depth(tmp_path: Path) -> None:
    raw = _write_tum_sequence(tmp_path / "raw")
    depth = raw / "fr1_floor" / "depth" / "1305031102.160407.png"
    cv2.imwrite(str(depth), np.full((240, 320), 5000, np.uint16))  # not registered to the 640x480 colour image
    report = check_raw("indoor", raw, progress=False)
    assert not report.ok
    assert any("1305031102.160407.png" in p.path + p.message and "480" in p.message for p in report.problems), \
        report.format()


def test_predictor_upsamples_probability_maps_of_other_methods(tmp_path: Path, monkeypatch) -> None:
    from test_evaluate_fixture import register_fake, write_checkpoint

    from psvnet.metrics import navigable
    from psvnet.resample import to_label_size

    register_fake(monkeypatch)
    predictor = psvnet.Predictor.from_checkpoint(write_checkpoint(tmp_path / "fake.pt", input_size=SIZE))
    depth = ground_depth(FRAME, K, height=1.0, far=12.0)
    rgb = np.zeros((*FRAME, 3), np.uint8)
    mask, polyline = predictor(depth, K, rgb)
    assert polyline is None  # no renderer: the probability map is the prediction
    normals = sne_normals(depth, K, horizon_mask=True)
    small = cv2.resize(np.ascontiguousarray(normals.transpose(1, 2, 0)), SIZE[::-1], interpolation=cv2.INTER_LINEAR)
    prob = (-np.clip(small[..., 1], -1, 1)).clip(0, 1)  # FakeMethod: p = -n_y
    expected = navigable(to_label_size(prob, FRAME, SIZE, "resize"))
    assert mask.any() and (mask != expected).mean() < 1e-3


def test_predictor_resizes_rgb_as_the_training_frames(tmp_path: Path, real_data: Path) -> None:
    """RGB-input E2: the Predictor's on-device area resize equals PreparedDataset's cv2.INTER_AREA."""
    from psvnet.resample import area_resize

    rgb = np.ascontiguousarray(cv2.imread(str(real_data / "kitti_road" / "testing" / "image_2" / "um_000000.png"))
                               [..., ::-1])
    expected = cv2.resize(rgb, SIZE[::-1], interpolation=cv2.INTER_AREA).astype(np.float32) / 255
    got = area_resize(torch.from_numpy(rgb.transpose(2, 0, 1).copy())[None].float() / 255, SIZE)[0]
    assert np.abs(got.numpy().transpose(1, 2, 0) - expected).max() < 1e-6
    path = write_tiny_psv(tmp_path / "rgb.pt", SIZE, params={"net2_input": "rgb"})
    method, _ = load_method(path)
    batch = {"rgb": torch.from_numpy(expected.transpose(2, 0, 1).copy())[None], "normals": torch.zeros(1, 3, *SIZE)}
    ref_mask, ref_poly = render_original(method, method.predict(batch)["polyline"][0].numpy(), rgb.shape[:2], SIZE,
                                         "resize")
    depth = np.ones(rgb.shape[:2], np.float32)
    mask, polyline = psvnet.Predictor.from_checkpoint(path)(depth, K, rgb)
    assert np.abs(polyline - ref_poly).max() < 1e-4 and (mask != ref_mask).sum() == 0
