"""``psvnet predict``: outputs at the original size, image folders, every method, bad checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from click.testing import CliRunner
from prepared_fixture import write_tiny_prepared, write_tiny_prior

from psvdata.errors import ConfigError, DataError
from psvdata.io import read_png, write_png
from psvnet.cli import main
from psvnet.evaluate import EvaluateConfig, evaluate
from psvnet.metrics import confusion_counts
from psvnet.predict import PredictConfig, predict
from psvnet.resample import to_original
from psvnet.train import TrainConfig, train

TINY_PSV = {"vertices": 8, "net1_base": 4, "net1_levels": 2, "net2_base": 2, "gcn_hidden": 8, "gcn_blocks": 1}


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("predict")
    prepared = write_tiny_prepared(root / "prepared", n_train=4, n_test=3, size=(48, 160))
    prior = write_tiny_prior(prepared, root / "prior.npy")
    train(TrainConfig(prepared=str(prepared), out=str(root / "run"), prior=str(prior),
                      steps=None, epochs=1, batch_size=4, input_size=(24, 80), params=TINY_PSV, monitor_frames=0))
    return prepared, root / "run" / "model.pt"


def test_predict_prepared_split_writes_masks_polylines_overlays(run: tuple[Path, Path], tmp_path: Path) -> None:
    prepared, model = run
    written = predict(PredictConfig(checkpoint=str(model), input=str(prepared), out=str(tmp_path), split="test",
                                    batch=2, method="psv"))
    assert [p.name for p in written] == [f"um_00000{i}_mask.png" for i in range(3)]
    mask = read_png(written[0], mode="gray")
    assert mask.shape == (48, 160) and set(np.unique(mask)) <= {0, 255}
    poly = json.loads((tmp_path / "um_000000_polyline.json").read_text())
    vertices = np.array(poly["vertices"])
    assert vertices.shape == (8, 2) and poly["width"] == 160 and poly["height"] == 48
    assert vertices[0, 0] < 0 < 159 < vertices[-1, 0]  # end vertices on (just outside) the side borders
    # the mask is the region below the polyline: pixels well below every vertex are inside
    assert (mask[int(np.ceil(vertices[:, 1].max())) + 1:] == 255).all()
    assert read_png(tmp_path / "um_000000_overlay.png").shape == (48, 160, 3)
    # evaluate scores exactly the masks predict writes (the polyline rendered at the label size)
    evaluate(model, prepared, "kitti", tmp_path / "eval" / "metrics.json", EvaluateConfig(examples=0, kitti_bev=False))
    scored = pd.read_csv(tmp_path / "eval" / "metrics_per_image.csv").set_index("frame")
    for path in written:
        frame = path.name.removesuffix("_mask.png")
        label = read_png(prepared / "test" / "label" / f"{frame}.png", mode="gray")
        expected = confusion_counts(read_png(path, mode="gray") > 0, label)
        assert scored.loc[frame, ["tp", "fp", "fn", "tn"]].tolist() == expected.tolist()


def test_to_original_maps_pixel_centres() -> None:
    pts = np.array([[-0.5, -0.5], [79.5, 23.5], [0.0, 0.0]])
    out = to_original(pts, (24, 80), (0, 48, 0, 160))
    assert out.tolist() == [[-0.5, -0.5], [159.5, 47.5], [0.5, 0.5]]
    crop = to_original(pts, (24, 80), (12, 36, 0, 160))
    assert crop[:, 1].tolist() == [11.5, 23.5 + 12, 0.0 + 12]


def test_image_folders_need_normals_unless_e2_reads_rgb(run: tuple[Path, Path], tmp_path: Path) -> None:
    prepared, model = run
    images = tmp_path / "images"
    images.mkdir()
    for k in range(2):
        write_png(images / f"frame{k}.png", read_png(prepared / f"test/rgb/um_00000{k}.png"))
    with pytest.raises(DataError, match="normals partner"):
        predict(PredictConfig(checkpoint=str(model), input=str(images), out=str(tmp_path / "o1")))
    (images / "normals").mkdir()
    for k in range(2):
        np.save(images / "normals" / f"frame{k}.npy", np.load(prepared / f"test/normals/um_00000{k}.npy"))
    written = predict(PredictConfig(checkpoint=str(model), input=str(images), out=str(tmp_path / "o2")))
    assert [p.name for p in written] == ["frame0_mask.png", "frame1_mask.png"]
    same = predict(PredictConfig(checkpoint=str(model), input=str(prepared), out=str(tmp_path / "o3"), split="test"))
    assert np.array_equal(read_png(written[0], mode="gray"), read_png(same[0], mode="gray"))


def test_rgb_input_psv_accepts_plain_images(run: tuple[Path, Path], tmp_path: Path) -> None:
    prepared, _ = run
    prior = write_tiny_prior(prepared, tmp_path / "prior.npy")
    train(TrainConfig(prepared=str(prepared), out=str(tmp_path / "rgb"), prior=str(prior),
                      steps=None, epochs=1, batch_size=4, input_size=(24, 80),
                      params={**TINY_PSV, "net2_input": "rgb"}, monitor_frames=0))
    images = tmp_path / "images"
    images.mkdir()
    write_png(images / "a.png", read_png(prepared / "test/rgb/um_000000.png"))
    written = predict(PredictConfig(checkpoint=str(tmp_path / "rgb" / "model.pt"), input=str(images),
                                    out=str(tmp_path / "out")))
    assert read_png(written[0], mode="gray").shape == (48, 160)


def test_net1_head_and_cli(run: tuple[Path, Path], tmp_path: Path) -> None:
    prepared, model = run
    result = CliRunner().invoke(main, ["predict", "--checkpoint", str(model), "--input", str(prepared), "--out",
                                       str(tmp_path), "--split", "test", "--head", "net1", "--batch", "3",
                                       "--no-overlay"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"um_00000{i}_mask.png" for i in range(3)]


def test_bad_checkpoints(run: tuple[Path, Path], tmp_path: Path) -> None:
    prepared, model = run
    with pytest.raises(DataError, match="method 'sne'"):
        predict(PredictConfig(checkpoint=str(model), input=str(prepared), out=str(tmp_path), method="sne"))
    ckpt = torch.load(model, weights_only=False)
    ckpt["method_params"] = {**ckpt["method_params"], "gcn_hidden": 16}
    torch.save(ckpt, tmp_path / "wrong.pt")
    with pytest.raises(DataError, match="incompatible weights"):
        predict(PredictConfig(checkpoint=str(tmp_path / "wrong.pt"), input=str(prepared), out=str(tmp_path)))
    ckpt["method_params"] = {**ckpt["method_params"], "colour": "red"}
    torch.save(ckpt, tmp_path / "unknown.pt")
    with pytest.raises(ConfigError, match="unknown keys"):
        predict(PredictConfig(checkpoint=str(tmp_path / "unknown.pt"), input=str(prepared), out=str(tmp_path)))
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    result = CliRunner().invoke(main, ["predict", "--checkpoint", str(tmp_path / "junk.pt"), "--input",
                                       str(prepared), "--out", str(tmp_path)])
    assert result.exit_code != 0 and "junk.pt" in result.output


@pytest.mark.parametrize("name", ["sne", "off"])
def test_baselines_predict_masks_without_polylines(run: tuple[Path, Path], tmp_path: Path, name: str) -> None:
    from psvnet.methods import method_class

    try:
        method_class(name)
    except ImportError as exc:  # written in parallel; skip until it imports
        pytest.skip(f"{name} does not import yet: {exc}")
    prepared, _ = run
    train(TrainConfig(prepared=str(prepared), out=str(tmp_path / "run"), method=name,
                      steps=None, epochs=1, batch_size=4, input_size=(32, 96), labels=0.0, monitor_frames=0))
    written = predict(PredictConfig(checkpoint=str(tmp_path / "run" / "model.pt"), input=str(prepared),
                                    out=str(tmp_path / "out"), split="test", method=name))
    assert len(written) == 3 and read_png(written[0], mode="gray").shape == (48, 160)
    assert not list((tmp_path / "out").glob("*_polyline.json"))
    assert len(list((tmp_path / "out").glob("*_overlay.png"))) == 3
