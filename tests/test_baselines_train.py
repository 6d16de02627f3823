"""The baselines through the generic training loop (``psvnet.train``): a labelled fraction trains
on the labelled subset, fraction 0 stores the seeded untrained network, and ``--resume`` continues."""

from __future__ import annotations

import json

import pytest
import torch
from prepared_fixture import write_tiny_prepared

from psvnet.checkpoint import load_method
from psvnet.data import PreparedDataset
from psvnet.methods import build_method
from psvnet.train import TrainConfig, train

SMALL = {"sne": {"depth": 18}, "off": {"variant": "b0"}}
SIZE = (48, 160)


@pytest.fixture(scope="module")
def prepared(tmp_path_factory) -> str:
    return str(write_tiny_prepared(tmp_path_factory.mktemp("tiny"), n_train=6, n_test=2, size=SIZE))


def batch_of(prepared: str, n: int = 2) -> dict[str, torch.Tensor]:
    dataset = PreparedDataset(prepared, "test", SIZE)
    samples = [dataset[i] for i in range(n)]
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


@pytest.mark.parametrize("name", ["sne", "off"])
def test_train_labelled_fraction_then_predict(name: str, prepared: str, tmp_path) -> None:
    config = TrainConfig(steps=None, prepared=prepared, out=str(tmp_path / name), method=name, labels=0.3, epochs=1,
                         batch_size=2, input_size=SIZE, monitor_frames=2, params=SMALL[name])
    result = train(config)
    assert result.trained and len(result.history) == 1
    resolved = json.loads((tmp_path / name / "config.json").read_text())
    assert resolved["trains_on"] == "labelled" and len(resolved["labelled_frames"]) == 2  # round(0.3 * 6)
    assert resolved["method_params"] == {**resolved["method_params"], **SMALL[name]}
    method, ckpt = load_method(result.model, expect_method=name)
    assert ckpt["epoch"] == 1 and ckpt["label_fraction"] == 0.3
    prob = method.predict(batch_of(prepared))["prob"]
    assert prob.shape == (2, *SIZE) and torch.isfinite(prob).all()


@pytest.mark.parametrize("name", ["sne", "off"])
def test_fraction_zero_stores_the_seeded_untrained_network(name: str, prepared: str, tmp_path) -> None:
    config = TrainConfig(steps=None, prepared=prepared, out=str(tmp_path / name), method=name, labels=0.0, epochs=1,
                         batch_size=2, input_size=SIZE, seed=3, params=SMALL[name])
    result = train(config)
    assert not result.trained and result.history == []
    resolved = json.loads((tmp_path / name / "config.json").read_text())
    assert resolved["trains_on"] == "none" and "untrained" in resolved["note"]
    method, ckpt = load_method(result.model, expect_method=name)
    assert ckpt["epoch"] == 0
    torch.manual_seed(3)
    fresh = build_method(name, SMALL[name], SIZE).eval()
    batch = batch_of(prepared)
    assert torch.equal(method.predict(batch)["prob"], fresh.predict(batch)["prob"])


def test_resume_continues_the_baseline_run(prepared: str, tmp_path) -> None:
    common = dict(prepared=prepared, out=str(tmp_path / "run"), method="off", labels=1.0, batch_size=3,
                  input_size=SIZE, monitor_frames=0, params={**SMALL["off"], "drop_path_rate": 0.0})
    train(TrainConfig(steps=None, epochs=1, **common))
    result = train(TrainConfig(steps=None, epochs=2, resume=True, **common))
    assert [row["epoch"] for row in result.history] == [1, 2]
    uninterrupted = train(TrainConfig(steps=None, epochs=2, **{**common, "out": str(tmp_path / "straight")}))
    a, _ = load_method(result.model)
    b, _ = load_method(uninterrupted.model)
    for (key, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.allclose(va.float(), vb.float(), atol=1e-5), key


def test_cli_train_then_predict_writes_masks_and_overlays(prepared: str, tmp_path) -> None:
    from click.testing import CliRunner

    from psvnet.cli import main

    runner = CliRunner()
    run = tmp_path / "off"
    absent = runner.invoke(main, ["train", "--params", str(tmp_path / "absent.yaml"), "--prepared", prepared])
    assert absent.exit_code == 2 and "absent.yaml: expected an existing parameters file" in absent.output
    (tmp_path / "empty.yaml").write_text("{}\n")  # the built-in defaults
    result = runner.invoke(main, ["train", "--params", str(tmp_path / "empty.yaml"), "--prepared", prepared,
                                  "--method", "off", "--labels", "0.3", "--epochs", "1", "--batch-size", "2",
                                  "--input-size", "48x160", "--out", str(run), "--set", "variant=b0"])
    assert result.exit_code == 0, result.output
    assert "off: OFF-Net MiT-b0 (from scratch), 3.71 M parameters, input 48x160" in result.output
    result = runner.invoke(main, ["predict", "--checkpoint", str(run / "model.pt"), "--input", prepared,
                                  "--out", str(tmp_path / "pred"), "--split", "test", "--method", "off"])
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (tmp_path / "pred").iterdir())
    assert names == ["um_000000_mask.png", "um_000000_overlay.png", "um_000001_mask.png", "um_000001_overlay.png"]
    result = runner.invoke(main, ["predict", "--checkpoint", str(run / "model.pt"), "--input", prepared,
                                  "--out", str(tmp_path / "pred2"), "--method", "sne"])
    assert result.exit_code != 0 and "method 'sne'" in result.output
