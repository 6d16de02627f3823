"""The generic training loop: run-dir contract, label fractions, reproducibility, resume, bad input, CLI."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from prepared_fixture import write_tiny_prepared, write_tiny_prior

from psvdata.errors import ConfigError, DataError
from psvdata.prior import load_prior
from psvnet.checkpoint import load_method
from psvnet.cli import main
from psvnet.cli.train import parse_labels
from psvnet.methods import METHODS
from psvnet.methods.base import Method
from psvnet.train import TrainConfig, train
from psvnet.train_config import load_train_config, run_dir

SIZE = (36, 120)
TINY_PSV = {"vertices": 8, "net1_base": 4, "net1_levels": 2, "net2_base": 2, "gcn_hidden": 8, "gcn_blocks": 1,
            "freeze_net1_at": 0.5}


@dataclass(frozen=True)
class TinyConfig:
    """A one-convolution method for loop tests; ``nan`` makes the loss NaN."""

    nan: bool = False
    lr: float = 0.1


class TinyMethod(Method):
    name = "tiny"
    Config = TinyConfig

    def __init__(self, config: TinyConfig, input_size: tuple[int, int], prior: np.ndarray | None = None) -> None:
        super().__init__(config, input_size, prior)
        self.conv = torch.nn.Conv2d(3, 2, 3, padding=1)

    def forward(self, batch: dict[str, torch.Tensor], epoch: int) -> dict[str, torch.Tensor]:
        logits = self.conv(batch["normals"])
        label = torch.where(batch["has_label"].view(-1, 1, 1), batch["label"], torch.full_like(batch["label"], 255))
        loss = torch.nn.functional.cross_entropy(logits, label, ignore_index=255)
        return {"loss": loss * float("nan") if self.config.nan else loss}

    def make_optimizers(self) -> list[torch.optim.Optimizer]:
        return [torch.optim.SGD(self.parameters(), lr=self.config.lr)]

    def trains_on(self, label_fraction: float) -> str:
        return "labelled" if label_fraction > 0 else "none"

    @torch.no_grad()
    def predict(self, batch: dict[str, torch.Tensor], head: str | None = None) -> dict[str, torch.Tensor]:
        return {"prob": self.conv(batch["normals"]).softmax(1)[:, 1]}


@pytest.fixture()
def tiny_method(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setitem(METHODS, "tiny", f"{__name__}:TinyMethod")
    return "tiny"


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("train")
    prepared = write_tiny_prepared(root / "prepared", n_train=6, n_test=2, size=(48, 160))
    return prepared, write_tiny_prior(prepared, root / "prior.npy")


def _config(data: tuple[Path, Path], out: Path, **kw: object) -> TrainConfig:
    prepared, prior = data
    values = {"prepared": str(prepared), "out": str(out), "prior": str(prior), "steps": None, "epochs": 1,
              "batch_size": 3, "input_size": SIZE, "params": TINY_PSV, "monitor_frames": 2, "val_fraction": 0.0, **kw}
    return TrainConfig(**values)  # type: ignore[arg-type]


def _same_weights(a: Path, b: Path) -> bool:
    sa, sb = torch.load(a, weights_only=False)["state_dict"], torch.load(b, weights_only=False)["state_dict"]
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_run_directory_contract(data: tuple[Path, Path], tmp_path: Path) -> None:
    result = train(_config(data, tmp_path / "run", epochs=2, labels=0.5, val_every=1))
    assert result.trained and len(result.history) == 2
    assert {p.name for p in (tmp_path / "run").iterdir()} == {"model.pt", "last.pt", "history.csv", "config.json",
                                                              "live"}
    live = json.loads((tmp_path / "run" / "live" / "metrics.json").read_text())
    assert live["step"] == 2 and 0 <= live["train_iou"] <= 1  # dvclive's last values (epoch 2)
    rows = list(csv.DictReader((tmp_path / "run" / "history.csv").open()))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert {"loss", "net1", "net2", "lr0", "lr1", "seconds", "train_iou"} <= set(rows[0])
    assert 0 <= float(rows[0]["train_iou"]) <= 1 and rows[1]["net1"] == "0.0"  # Net-I frozen after epoch 1
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["method"] == "psv" and config["trained"] and config["trains_on"] == "all"
    assert len(config["labelled_frames"]) == 3 and config["git_rev"]
    method, ckpt = load_method(tmp_path / "run" / "model.pt")
    assert ckpt["epoch"] == 2 and ckpt["label_fraction"] == 0.5 and ckpt["prior"].shape == SIZE
    assert type(method).__name__ == "PSVMethod" and method.net1_frozen is False  # rebuilt fresh, eval mode
    assert not method.training


def test_label_subsets_are_nested(data: tuple[Path, Path], tmp_path: Path, tiny_method: str) -> None:
    frames = {}
    for fraction in (0.2, 0.5, 1.0):
        train(_config(data, tmp_path / str(fraction), method=tiny_method, labels=fraction, params={}))
        frames[fraction] = set(json.loads((tmp_path / str(fraction) / "config.json").read_text())["labelled_frames"])
    assert len(frames[0.2]) == 1 and len(frames[0.5]) == 3 and len(frames[1.0]) == 6
    assert frames[0.2] <= frames[0.5] <= frames[1.0]


def test_untrained_method_writes_seeded_initial_weights(data: tuple[Path, Path], tmp_path: Path,
                                                         tiny_method: str) -> None:
    result = train(_config(data, tmp_path / "a", method=tiny_method, labels=0.0, params={}))
    train(_config(data, tmp_path / "b", method=tiny_method, labels=0.0, params={}))
    assert not result.trained
    config = json.loads((tmp_path / "a" / "config.json").read_text())
    assert config["trained"] is False and "untrained" in config["note"]
    _, ckpt = load_method(tmp_path / "a" / "model.pt")
    assert ckpt["epoch"] == 0
    assert _same_weights(tmp_path / "a" / "model.pt", tmp_path / "b" / "model.pt")


def test_same_seed_same_weights_and_resume(data: tuple[Path, Path], tmp_path: Path) -> None:
    train(_config(data, tmp_path / "a"))
    train(_config(data, tmp_path / "b"))
    assert _same_weights(tmp_path / "a" / "model.pt", tmp_path / "b" / "model.pt")
    train(_config(data, tmp_path / "c", seed=1))
    assert not _same_weights(tmp_path / "a" / "model.pt", tmp_path / "c" / "model.pt")
    # interrupted after epoch 1 of 2, then resumed == uninterrupted 2 epochs (Net-I freezes in epoch 2)
    train(_config(data, tmp_path / "full", epochs=2))
    train(_config(data, tmp_path / "resumed", epochs=1))
    result = train(_config(data, tmp_path / "resumed", epochs=2, resume=True))
    assert [row["epoch"] for row in result.history] == [1, 2]
    assert _same_weights(tmp_path / "full" / "model.pt", tmp_path / "resumed" / "model.pt")
    with pytest.raises(DataError, match="same run"):
        train(_config(data, tmp_path / "resumed", epochs=3, resume=True, labels=0.5))
    final = torch.load(tmp_path / "full" / "model.pt", weights_only=False)
    assert "state_dict" in final and not {"optimizers", "schedulers", "rng"} & set(final)
    shutil.copy(tmp_path / "full" / "model.pt", tmp_path / "full" / "last.pt")
    with pytest.raises(DataError, match="without one"):
        train(_config(data, tmp_path / "full", epochs=3, resume=True))


def test_folder_without_labels_is_rejected_when_labels_are_requested(tmp_path: Path) -> None:
    prepared = write_tiny_prepared(tmp_path / "p", n_train=3, n_test=1, size=(48, 160), labelled=False)
    prior = tmp_path / "prior.npy"
    np.save(prior, np.full((48, 160), 0.5, np.float32))
    with pytest.raises(DataError, match="no labelled frame outside the validation part"):
        train(_config((prepared, prior), tmp_path / "run", labels=0.3))


def test_bad_priors(tmp_path: Path) -> None:
    path = tmp_path / "prior.npy"
    for array, message in ((np.full((3, 48, 160), 0.5, np.float32), "2-D"),
                           (np.full((48, 48), 0.5, np.float32), "aspect ratio"),
                           (np.full((48, 160), 1.5, np.float32), r"\[0, 1\]"),
                           (np.full((48, 160), np.nan, np.float32), "finite")):
        np.save(path, array)
        with pytest.raises(DataError, match=message):
            load_prior(path, SIZE)
    np.save(path, np.linspace(0.1, 0.9, 48 * 160, dtype=np.float32).reshape(48, 160))
    assert load_prior(path, SIZE).shape == SIZE


def test_nan_loss_names_epoch_step_and_frames(data: tuple[Path, Path], tmp_path: Path, tiny_method: str) -> None:
    with pytest.raises(FloatingPointError, match=r"epoch 1, step 1 .*frames \['um_0000"):
        train(_config(data, tmp_path / "run", method=tiny_method, labels=1.0, params={"nan": True}))


def test_cli_train_with_params_file_and_overrides(data: tuple[Path, Path], tmp_path: Path) -> None:
    prepared, prior = data
    params = tmp_path / "params.yaml"
    params.write_text("train:\n  common:\n    epochs: 3\n    batch_size: 6\n    input_size: [36, 120]\n"
                      "  psv:\n    vertices: 8\n    net1_base: 4\n    net1_levels: 2\n    net2_base: 2\n"
                      "    gcn_hidden: 8\n    gcn_blocks: 1\n  sne:\n    depth: 18\n")
    run = tmp_path / "run"
    result = CliRunner().invoke(main, ["train", "--params", str(params), "--prepared", str(prepared), "--prior",
                                       str(prior), "--out", str(run), "--epochs", "1", "--set", "gcn_blocks=2",
                                       "--labels", "0"])
    assert result.exit_code == 0, result.output
    config = json.loads((run / "config.json").read_text())
    assert config["epochs"] == 1 and config["batch_size"] == 6 and config["method_params"]["gcn_blocks"] == 2
    bad = CliRunner().invoke(main, ["train", "--params", str(params), "--prepared", str(prepared), "--prior",
                                    str(prior), "--out", str(run), "--set", "nonsense=1"])
    assert bad.exit_code != 0 and "unknown keys" in bad.output


def test_dataset_defaults_percent_labels_and_default_run_dir(tmp_path: Path) -> None:
    params = tmp_path / "params.yaml"
    params.write_text("train:\n  common: {epochs: 2, input_size: [32, 96]}\n  psv: {vertices: 30}\n"
                      "datasets:\n  cityscapes: {prepared: P, prior: Q.npy, input_size: [48, 96], runs: R,\n"
                      "               psv: {vertices: 50}}\n")
    config = load_train_config(params, {"dataset": "cityscapes", "method": "psv", "labels": 0.3})
    assert (config.prepared, config.prior, config.input_size) == ("P", "Q.npy", (48, 96))
    assert config.epochs == 2 and config.params["vertices"] == 50
    assert Path(config.out) == Path("R/cityscapes/psv/labels_30")
    override = load_train_config(params, {"dataset": "cityscapes", "input_size": (24, 48), "out": "X"},
                                 {"vertices": 7})
    assert override.input_size == (24, 48) and override.out == "X" and override.params["vertices"] == 7
    assert run_dir("runs", "kitti", "sne", 0.01) == Path("runs/kitti/sne/labels_1")
    assert parse_labels("1%") == pytest.approx(0.01) and parse_labels("0.3") == pytest.approx(0.3)
    with pytest.raises(click.BadParameter):
        parse_labels("some")
    params.write_text("train:\n  common: {epochs: 2, batch_size: 4}\n  psv: {vertices: 30, epochs: 9}\n"
                      "datasets:\n  kitti: {prepared: P, prior: Q.npy, input_size: [48, 96], sne: {batch_size: 1}}\n")
    psv = load_train_config(params, {"dataset": "kitti", "method": "psv"})
    assert (psv.epochs, psv.batch_size) == (9, 4) and "epochs" not in psv.params
    sne = load_train_config(params, {"dataset": "kitti", "method": "sne"})
    assert (sne.epochs, sne.batch_size) == (2, 1) and "batch_size" not in sne.params
    assert load_train_config(params, {"dataset": "kitti", "method": "psv", "epochs": 1}).epochs == 1
    params.write_text("train:\n  epochs: 3\n")
    with pytest.raises(ConfigError, match="unknown keys \\['epochs'\\]"):
        load_train_config(params, {"dataset": "kitti"})
