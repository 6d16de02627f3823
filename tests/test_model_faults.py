"""Fault injection on the model side (issue 28): one case per fault, each a clear error (ValueError naming the
input for :class:`psvnet.Predictor`; DataError naming the file, and exit code 2 on the CLI) instead of a
plausible answer or a traceback. See docs/bad-input.md, section "Model side"."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from test_evaluate_fixture import register_fake, write_checkpoint, write_prepared
from tinypsv import ground_depth, write_tiny_psv

import psvnet
from psvdata.errors import DataError
from psvdata.io import read_png, write_json, write_png
from psvdata.layout import prepared_frames
from psvnet.checkpoint import load_checkpoint
from psvnet.cli import main
from psvnet.data import PreparedDataset
from psvnet.evaluate import SCHEMA
from psvnet.report.collect import collect

SIZE = (32, 96)
FRAME = (75, 250)
K = np.array([[200.0, 0.0, 125.0], [0.0, 200.0, 30.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def predictor(tmp_path_factory) -> psvnet.Predictor:
    return psvnet.Predictor.from_checkpoint(write_tiny_psv(tmp_path_factory.mktemp("faults") / "model.pt", SIZE))


@pytest.fixture(scope="module")
def rgb_predictor(tmp_path_factory) -> psvnet.Predictor:
    """A predictor that reads the RGB image (as SNE-RoadSeg and OFF-Net do)."""
    path = write_tiny_psv(tmp_path_factory.mktemp("faults") / "rgb.pt", SIZE, params={"net2_input": "rgb"})
    return psvnet.Predictor.from_checkpoint(path)


@pytest.fixture
def fake(monkeypatch):
    register_fake(monkeypatch)


def _cli(*args: str):
    return CliRunner().invoke(main, list(args))


def _user_error(result, *texts: str) -> None:
    """Exit code 2, one ``Error:`` line holding every text, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert "Traceback" not in result.output and result.output.count("Error:") == 1, result.output
    for text in texts:
        assert text in result.output, (text, result.output)


# 1. Predictor input contracts

@pytest.mark.parametrize("garbage, found", [
    (lambda d: np.zeros_like(d), "found none (all zero) in frame 0"),
    (lambda d: np.full_like(d, np.nan), f"found {FRAME[0] * FRAME[1]} NaN"),
    (lambda d: np.full_like(d, np.inf), f"{FRAME[0] * FRAME[1]} infinite"),
    (lambda d: -d, f"{FRAME[0] * FRAME[1]} negative"),
    (lambda d: np.where(np.arange(d.size).reshape(d.shape) % 97 == 0, np.nan, d), "NaN"),  # a few NaN
])
def test_predictor_refuses_garbage_depth(predictor, garbage, found) -> None:
    with pytest.raises(ValueError, match="depth: expected") as err:
        predictor(garbage(ground_depth(FRAME, K)).astype(np.float32), K)
    assert found in str(err.value)


def test_predictor_names_the_empty_frame_of_a_batch(predictor) -> None:
    depth = ground_depth(FRAME, K)
    with pytest.raises(ValueError, match="found none \\(all zero\\) in frame 1 of 2"):
        predictor(np.stack([depth, np.zeros_like(depth)]), K)


@pytest.mark.parametrize("change, found", [
    ({(0, 0): 0.0}, "fx = 0"),
    ({(0, 0): -200.0}, "fx = -200"),
    ({(1, 1): -200.0}, "fy = -200"),
    ({(0, 2): 600.0}, "cx = 600"),  # K of a larger image
    ({(1, 2): -40.0}, "cy = -40"),
    ({(0, 0): np.nan}, "1 NaN or infinite"),
])
def test_predictor_refuses_bad_intrinsics(predictor, change, found) -> None:
    bad = K.copy()
    for where, value in change.items():
        bad[where] = value
    with pytest.raises(ValueError, match="K: expected") as err:
        predictor(ground_depth(FRAME, K), bad)
    assert found in str(err.value)


def test_predictor_refuses_a_channel_axis_on_depth(predictor, rgb_predictor) -> None:
    depth = ground_depth(FRAME, K)[..., None]
    rgb = np.zeros((*FRAME, 3), np.uint8)
    for p, args in ((predictor, ()), (rgb_predictor, (rgb,))):  # the RGB reader blamed rgb before
        with pytest.raises(ValueError, match=r"depth: expected \(H, W\) or \(B, H, W\), found \(75, 250, 1\)"):
            p(depth, K, *args)


def test_predictor_checks_the_rgb_range(rgb_predictor) -> None:
    depth = ground_depth(FRAME, K)
    rgb = np.random.default_rng(0).integers(0, 256, (*FRAME, 3), dtype=np.uint8)
    mask, polyline = rgb_predictor(depth, K, rgb)
    as_float = rgb_predictor(depth, K, rgb.astype(np.float32) / 255.0)  # float in [0, 1]: the same answer
    assert (as_float[0] == mask).all() and np.abs(as_float[1] - polyline).max() < 1e-4
    with pytest.raises(ValueError, match=r"rgb: expected uint8 \(0..255\) or float in \[0, 1\], found float32 "
                                         r"values in \[0, 255\]"):
        rgb_predictor(depth, K, rgb.astype(np.float32))
    with pytest.raises(ValueError, match="found dtype int64"):
        rgb_predictor(depth, K, rgb.astype(np.int64))


def test_predictor_batch_of_mixed_sizes(predictor) -> None:
    a, b = ground_depth(FRAME, K), ground_depth((60, 200), K)
    with pytest.raises(ValueError, match=r"depth: expected a batch of frames of one size, found sizes "
                                         r"\(75, 250\), \(60, 200\)"):
        predictor([a, b], K)
    masks, polylines = predictor([a, a], K)  # a list of one size is a batch
    stacked = predictor(np.stack([a, a]), K)
    assert (masks == stacked[0]).all() and (polylines == stacked[1]).all()


# 2, 3. Prepared normals and labels

def _frame(root: Path):
    return prepared_frames(root, "test")[0]


def test_non_finite_normals_name_the_file(tmp_path) -> None:
    root = write_prepared(tmp_path / "prep", n_test=1)
    path = root / _frame(root).row["normals"]
    normals = np.load(path)
    normals[:, 3, 4] = np.nan
    np.save(path, normals)
    with pytest.raises(DataError, match="expected finite normals, found 3 NaN or infinite values of 288") as err:
        _frame(root).normals()
    assert str(path) in str(err.value)
    with pytest.raises(DataError, match=str(path)):  # train, evaluate and predict read frames here
        PreparedDataset(root, "test", (4, 6))[0]


def test_truncated_normals_name_the_file(tmp_path) -> None:
    root = write_prepared(tmp_path / "prep", n_test=1)
    path = root / _frame(root).row["normals"]
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(DataError, match="a complete numpy .npy file of normals, found a file numpy cannot read") as err:
        _frame(root).normals()
    assert str(path) in str(err.value) and "truncated" in str(err.value)


def test_label_values_outside_the_table_name_the_file(tmp_path) -> None:
    root = write_prepared(tmp_path / "prep", n_test=1)
    path = root / _frame(root).row["label"]
    label = read_png(path, mode="gray")
    label[2, :5] = 7
    label[3, :2] = 128
    write_png(path, label)
    with pytest.raises(DataError, match=r"found values 7 x 5, 128 x 2 \(7 of 96 pixels\)") as err:
        _frame(root).label()
    assert str(path) in str(err.value)


def test_valid_frames_read_unchanged(tmp_path) -> None:
    root = write_prepared(tmp_path / "prep", n_test=1)
    frame = _frame(root)
    normals, label = frame.normals(), frame.label()
    assert normals.tobytes() == np.load(root / frame.row["normals"]).tobytes()
    assert label.tobytes() == read_png(root / frame.row["label"], mode="gray").tobytes()


def test_evaluate_and_predict_refuse_damaged_frames(tmp_path, fake) -> None:
    root = write_prepared(tmp_path / "prep", n_test=2)
    ckpt = write_checkpoint(tmp_path / "model.pt", input_size=(4, 6))
    frame = prepared_frames(root, "test")[1]
    label_path, normals_path = root / frame.row["label"], root / frame.row["normals"]
    label = read_png(label_path, mode="gray")
    label[2, 0] = 2
    write_png(label_path, label)
    out = tmp_path / "m.json"
    _user_error(_cli("evaluate", "--checkpoint", str(ckpt), "--prepared", str(root), "--dataset", "kitti",
                     "--out", str(out)), str(label_path), "found values 2 x 1")
    assert not out.exists()
    normals = np.load(normals_path)
    normals[0, 0, 0] = np.inf
    np.save(normals_path, normals)
    _user_error(_cli("predict", "--checkpoint", str(ckpt), "--input", str(root), "--out", str(tmp_path / "pred")),
                str(normals_path), "finite normals")


def test_predict_that_fails_part_way_leaves_no_partial_masks(tmp_path, fake) -> None:
    root = write_prepared(tmp_path / "prep", n_test=3)
    ckpt = write_checkpoint(tmp_path / "model.pt", input_size=(4, 6))
    bad = root / prepared_frames(root, "test")[2].row["normals"]
    bad.write_bytes(bad.read_bytes()[:100])  # the third frame: the first two are written before it is read
    out = tmp_path / "pred"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    _user_error(_cli("predict", "--checkpoint", str(ckpt), "--input", str(root), "--out", str(out), "--batch", "1"),
                str(bad), "truncated")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]  # no mask, overlay or polyline of frames 0, 1


def test_evaluate_that_fails_part_way_leaves_no_examples(tmp_path, fake) -> None:
    root = write_prepared(tmp_path / "prep", n_test=3)
    ckpt = write_checkpoint(tmp_path / "model.pt", input_size=(4, 6))
    bad = root / prepared_frames(root, "test")[2].row["normals"]
    bad.write_bytes(bad.read_bytes()[:100])  # the third frame: the first two's examples are saved before it is read
    out = tmp_path / "eval" / "metrics.json"
    _user_error(_cli("evaluate", "--checkpoint", str(ckpt), "--prepared", str(root), "--dataset", "kitti",
                     "--out", str(out), "--examples", "3", "--batch-size", "1"), str(bad), "truncated")
    assert not out.parent.exists() or not any(out.parent.rglob("*.*"))  # no example, no metrics


def test_predict_refuses_an_index_without_frames(tmp_path, fake) -> None:
    root = write_prepared(tmp_path / "prep", n_test=1)
    index = root / "index.csv"
    index.write_text(index.read_text().splitlines()[0] + "\n")
    ckpt = write_checkpoint(tmp_path / "model.pt", input_size=(4, 6))
    _user_error(_cli("predict", "--checkpoint", str(ckpt), "--input", str(root), "--out", str(tmp_path / "pred")),
                str(index), "expected frames to predict, found none")


# 4. psvnet plan: the calibration must be for the mask's size

def test_plan_refuses_a_calibration_of_another_size(tmp_path) -> None:
    mask = np.zeros((125, 414), np.uint8)
    mask[70:, 100:300] = 255
    write_png(tmp_path / "mask.png", mask)
    big = [[481.0, 0.0, 406.0], [0.0, 481.0, 115.2], [0.0, 0.0, 1.0]]  # the camera at twice the mask's size
    write_json(tmp_path / "calib.json", {"K": big, "camera_height_m": 1.65})
    (tmp_path / "empty.yaml").write_text("")
    args = ["plan", "--mask", str(tmp_path / "mask.png"), "--calib", str(tmp_path / "calib.json"),
            "--params", str(tmp_path / "empty.yaml")]
    _user_error(_cli(*args, "--out", str(tmp_path / "out")), str(tmp_path / "calib.json"),
                "principal point near the centre of the 125x414 (HxW) image", "found cx=406, cy=115.2")
    assert not (tmp_path / "out").exists()
    result = _cli(*args, "--calib-size", "250,828", "--out", str(tmp_path / "sized"))  # said: it fits
    assert result.exit_code == 0, result.output


# 5. psvnet report: metrics files of the schema without its keys

def _metrics(**changes) -> dict:
    record = {"schema": SCHEMA, "method": "psv", "train_dataset": "kitti", "test_dataset": "kitti",
              "label_fraction": 0.0, "head": "net2", "fit": "resize", "n_images": 1,
              "per_image": {"iou": {"mean": 0.5, "std": 0.0}}, "pooled": {"iou": 0.5}}
    return {k: v for k, v in {**record, **changes}.items() if v is not None}


@pytest.mark.parametrize("missing", ["method", "per_image"])
def test_report_names_a_metrics_file_without_its_keys(tmp_path, missing) -> None:
    runs = tmp_path / "runs"
    write_json(runs / "a" / "metrics.json", _metrics())
    write_json(runs / "b" / "metrics.json", _metrics(**{missing: None}, test_dataset="orfd"))
    assert len(collect([runs / "a"])[0]) == 1
    with pytest.raises(DataError, match=f"found no {missing}") as err:
        collect([runs])  # in a searched folder too: it claims the schema
    assert str(runs / "b" / "metrics.json") in str(err.value)
    _user_error(_cli("report", "--runs", str(runs), "--out", str(tmp_path / "reports")),
                str(runs / "b" / "metrics.json"), f"no {missing}")
    assert not (tmp_path / "reports").exists()


# 6. a directory as --checkpoint

def test_a_directory_as_checkpoint_says_so(tmp_path, fake) -> None:
    run = tmp_path / "run"
    write_checkpoint(run / "model.pt")
    with pytest.raises(DataError, match=f"expected a psvnet checkpoint file .*, found a directory \\(pass "
                                        f"{run / 'model.pt'}\\)"):
        load_checkpoint(run)
    root = write_prepared(tmp_path / "prep", n_test=1)
    _user_error(_cli("info", str(run)), "found a directory")
    _user_error(_cli("evaluate", "--checkpoint", str(run), "--prepared", str(root), "--dataset", "kitti",
                     "--out", str(tmp_path / "m.json")), "found a directory", "model.pt")
    _user_error(_cli("predict", "--checkpoint", str(run), "--input", str(root), "--out", str(tmp_path / "p")),
                "found a directory")
    with pytest.raises(DataError, match="found no such file"):
        load_checkpoint(tmp_path / "none.pt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="found a directory \\(pass the model.pt file of a training run\\)"):
        load_checkpoint(tmp_path / "empty")
