"""The budget rule, the validation split, checkpoint selection, batch-norm recalibration, the one decision
rule (exact ties) and the collapse detector (issue 11)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from prepared_fixture import write_tiny_prepared

from psvdata.errors import DataError
from psvdata.io import read_png
from psvnet.checkpoint import load_method
from psvnet.data import PreparedDataset, labelled_subset, validation_subset
from psvnet.evaluate import EvaluateConfig, evaluate
from psvnet.methods import METHODS
from psvnet.methods.base import Method
from psvnet.metrics import collapse_reason, confusion_counts, metrics_from_counts, navigable
from psvnet.train import TrainConfig, train
from psvnet.train_config import checkpoint_rule
from psvnet.train_monitor import mean_iou

SIZE = (24, 80)


@dataclass(frozen=True)
class BNConfig:
    """A two-layer network with batch norm in between; ``lr`` 0 and ``zero`` make an exact tie."""

    lr: float = 0.05
    zero: bool = False


class BNMethod(Method):
    name = "bn"
    Config = BNConfig

    def __init__(self, config: BNConfig, input_size: tuple[int, int], prior: np.ndarray | None = None) -> None:
        super().__init__(config, input_size, prior)
        self.net = torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.BatchNorm2d(8),
                                       torch.nn.ReLU(), torch.nn.Conv2d(8, 2, 1))
        if config.zero:
            for p in self.net[3].parameters():
                torch.nn.init.zeros_(p)

    def forward(self, batch: dict[str, torch.Tensor], epoch: int) -> dict[str, torch.Tensor]:
        label = torch.where(batch["has_label"].view(-1, 1, 1), batch["label"], torch.full_like(batch["label"], 255))
        loss = torch.nn.functional.cross_entropy(self.net(batch["normals"] * 10.0 + 5.0), label, ignore_index=255)
        return {"loss": loss}

    def make_optimizers(self) -> list[torch.optim.Optimizer]:
        return [torch.optim.SGD(self.parameters(), lr=self.config.lr, momentum=0.9)]

    def trains_on(self, label_fraction: float) -> str:
        return "labelled" if label_fraction > 0 else "none"

    @torch.no_grad()
    def predict(self, batch: dict[str, torch.Tensor], head: str | None = None) -> dict[str, torch.Tensor]:
        return {"prob": self.net(batch["normals"] * 10.0 + 5.0).softmax(1)[:, 1]}


class SelfMethod(BNMethod):
    """BNMethod that also trains at 0 % labels, on a target read from the normals (a self-supervised stand-in)."""

    name = "bn_self"

    def forward(self, batch: dict[str, torch.Tensor], epoch: int) -> dict[str, torch.Tensor]:
        target = (batch["normals"][:, 1] < -0.5).long()  # the road of the tiny frames faces straight up
        return {"loss": torch.nn.functional.cross_entropy(self.net(batch["normals"] * 10.0 + 5.0), target)}

    def trains_on(self, label_fraction: float) -> str:
        return "all"


@pytest.fixture()
def bn_method(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setitem(METHODS, "bn", f"{__name__}:BNMethod")
    return "bn"


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tiny_prepared(tmp_path_factory.mktemp("budget") / "prepared", n_train=8, n_test=2, size=(48, 160))


def _config(prepared: Path, out: Path, **kw: object) -> TrainConfig:
    values = {"prepared": str(prepared), "out": str(out), "method": "bn", "labels": 1.0, "steps": 6,
              "batch_size": 2, "input_size": SIZE, "val_fraction": 0.25, "val_every": 1, "monitor_frames": 4, **kw}
    return TrainConfig(**values)  # type: ignore[arg-type]


def test_validation_subset_is_held_out_seeded_and_never_everything() -> None:
    assert validation_subset([True], 0.2, 0).size == 0 and validation_subset([], 0.2, 0).size == 0
    assert validation_subset([True] * 10, 0.0, 0).size == 0
    has = [True, False] * 10  # 10 labelled frames at the even indices
    val = validation_subset(has, 0.2, 3)
    assert val.size == 2 and all(i % 2 == 0 for i in val) and np.array_equal(val, validation_subset(has, 0.2, 3))
    assert validation_subset([True, True], 0.9, 0).size == 1  # one labelled frame stays for training
    assert not np.array_equal(validation_subset([True] * 40, 0.2, 0), validation_subset([True] * 40, 0.2, 1))


def test_one_budget_in_steps_for_every_label_fraction(prepared: Path, tmp_path: Path, bn_method: str) -> None:
    full = train(_config(prepared, tmp_path / "full"))
    one = train(_config(prepared, tmp_path / "one", labels=0.01))
    # 6 training frames (2 of 8 validate): 3 batches per epoch -> 2 epochs; 1 frame: 1 batch -> 6 epochs
    assert [r["step"] for r in full.history] == [3, 6] and [r["step"] for r in one.history] == [1, 2, 3, 4, 5, 6]
    config = json.loads((tmp_path / "one" / "config.json").read_text())
    assert len(config["val_frames"]) == 2 and len(config["labelled_frames"]) == 1
    assert not set(config["val_frames"]) & set(config["labelled_frames"])
    full_config = json.loads((tmp_path / "full" / "config.json").read_text())
    assert full_config["val_frames"] == config["val_frames"]  # the same validation frames for every fraction
    assert set(config["labelled_frames"]) <= set(full_config["labelled_frames"])
    assert labelled_subset(6, 0.01, 0).size == 1
    summary = torch.load(tmp_path / "one" / "model.pt", weights_only=False)["training"]
    assert (summary["steps"], summary["epochs"], summary["budget"]) == (6, 6, "6 steps")
    assert summary["frames"] == summary["labelled_frames"] == 1 and summary["val_frames"] == 2
    assert summary["initialisation"] == "from scratch" and summary["converged"] in (True, False)


def test_best_validation_checkpoint_is_kept(prepared: Path, tmp_path: Path, bn_method: str) -> None:
    result = train(_config(prepared, tmp_path / "run", steps=12, batch_size=1, select="best_val",
                           params={"lr": 0.5}))
    vals = [row["val_iou"] for row in result.history]
    ckpt = torch.load(tmp_path / "run" / "model.pt", weights_only=False)
    best = int(np.argmax(vals))
    assert ckpt["training"]["selected_epoch"] == best + 1 and ckpt["training"]["best_val_iou"] == max(vals)
    method, _ = load_method(tmp_path / "run" / "model.pt")
    data = PreparedDataset(prepared, "train", SIZE)
    names = json.loads((tmp_path / "run" / "config.json").read_text())["val_frames"]
    idx = [i for i, f in enumerate(data.frames) if f.frame in names]
    batch = {k: torch.stack([data[i][k] for i in idx]) for k in data[0]}
    assert mean_iou(method, batch) == pytest.approx(max(vals), abs=1e-9)
    last = train(_config(prepared, tmp_path / "last", steps=12, batch_size=1, select="last", params={"lr": 0.5}))
    kept = torch.load(tmp_path / "last" / "model.pt", weights_only=False)["training"]
    assert kept["selected_epoch"] == last.history[-1]["epoch"] and kept["select"] == "last"


def test_zero_label_run_keeps_its_last_weights_labelled_runs_the_best(prepared: Path, tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """One checkpoint rule for every method: best validation for a labelled run, the last weights at 0 % (whose
    validation labels are a monitor only), whatever ``select`` says."""
    assert checkpoint_rule("best_val", 0.3, True) == "best_val"
    assert checkpoint_rule("best_val", 0.0, True) == checkpoint_rule("best_val", 0.3, False) == "last"
    assert checkpoint_rule("last", 0.3, True) == "last"
    monkeypatch.setitem(METHODS, "bn_self", f"{__name__}:SelfMethod")
    runs = {labels: train(_config(prepared, tmp_path / f"run{labels}", method="bn_self", labels=labels, steps=12,
                                  batch_size=6, select="best_val", params={"lr": 0.5})) for labels in (0.0, 1.0)}
    for labels, result in runs.items():
        vals = [row["val_iou"] for row in result.history]
        kept = torch.load(result.model, weights_only=False)["training"]
        assert vals[-1] < max(vals)  # the curve's last point is not its best: the rule decides the weights kept
        expected = result.history[-1]["epoch"] if labels == 0 else int(np.argmax(vals)) + 1
        assert (kept["select"], kept["selected_epoch"]) == ("last" if labels == 0 else "best_val", expected)
        # the rule, not a fallback: no warning at 0 %, and no copy of the best weights carried in the files
        assert not any("best_val" in w for w in json.loads((result.out / "config.json").read_text())["warnings"])
        assert (torch.load(result.out / "last.pt", weights_only=False)["selected"] is None) == (labels == 0)


def test_batchnorm_recalibration_makes_eval_mode_agree_with_train_mode(prepared: Path, tmp_path: Path,
                                                                       bn_method: str) -> None:
    data = PreparedDataset(prepared, "train", SIZE)
    batch = {k: torch.stack([data[i][k] for i in range(len(data))]) for k in data[0]}

    def gap(run: str, **kw: object) -> float:
        """|eval-mode IoU - train-mode IoU| on the training frames after a short run."""
        train(_config(prepared, tmp_path / run, steps=3, val_fraction=0.0, **kw))
        method, _ = load_method(tmp_path / run / "model.pt")
        method.train()
        pred = navigable(method.net(batch["normals"] * 10.0 + 5.0).softmax(1)[:, 1]).detach().numpy()
        label = batch["label"].numpy().astype(np.uint8)
        counts = np.stack([confusion_counts(p, lab) for p, lab in zip(pred, label, strict=True)])
        return abs(mean_iou(method, batch) - float(np.nanmean(metrics_from_counts(counts)["iou"])))

    assert gap("recalibrated") < 0.02  # model.pt holds statistics re-estimated on the training frames
    assert gap("running_averages", bn_frames=0) > 0.02  # what 3 momentum updates leave: mostly the init


def test_exact_ties_are_not_navigable_in_train_evaluate_and_predict(prepared: Path, tmp_path: Path,
                                                                    bn_method: str) -> None:
    assert not navigable(np.float32(0.5)) and not bool(navigable(torch.tensor(0.5))) and navigable(0.5000001)
    train(_config(prepared, tmp_path / "run", steps=1, params={"lr": 0.0, "zero": True}))
    method, _ = load_method(tmp_path / "run" / "model.pt")
    data = PreparedDataset(prepared, "test", SIZE)
    batch = {k: torch.stack([data[i][k] for i in range(len(data))]) for k in data[0]}
    assert torch.all(method.predict(batch)["prob"] == 0.5)  # an exact tie everywhere
    assert mean_iou(method, batch) == 0.0
    metrics = evaluate(tmp_path / "run" / "model.pt", prepared, "kitti", tmp_path / "eval" / "metrics.json",
                       EvaluateConfig(kitti_bev=False))
    assert metrics["predicted_positive_share"] == 0.0 and metrics["per_image"]["recall"]["mean"] == 0.0
    assert metrics["collapsed"] and "almost nothing" in metrics["collapse_reason"]
    assert metrics["training"]["steps"] == 3  # 1 step rounded up to the whole epoch of 3 batches
    from psvnet.predict import PredictConfig, predict
    predict(PredictConfig(checkpoint=str(tmp_path / "run" / "model.pt"), input=str(prepared),
                          out=str(tmp_path / "pred"), split="test", overlay=False))
    masks = sorted((tmp_path / "pred").glob("*_mask.png"))
    assert masks and all(read_png(m).max() == 0 for m in masks)


def test_collapse_reason_on_constant_and_normal_predictions() -> None:
    label = np.zeros((10, 10), np.uint8)
    label[5:] = 1
    everything = confusion_counts(np.ones_like(label, bool), label)
    nothing = confusion_counts(np.zeros_like(label, bool), label)
    good = confusion_counts(label == 1, label)
    assert "almost everything" in collapse_reason(everything)
    assert "almost nothing" in collapse_reason(nothing)
    assert collapse_reason(good) is None and collapse_reason(np.stack([good, good])) is None
    bottom = np.zeros_like(label, bool)
    bottom[9, 0] = True  # 1 % positive: near constant
    assert collapse_reason(confusion_counts(bottom, label)) is not None


def test_resume_refuses_another_run(prepared: Path, tmp_path: Path, bn_method: str) -> None:
    train(_config(prepared, tmp_path / "run", steps=3))
    with pytest.raises(DataError, match=r"seed: 0 -> 1.*batch_size: 2 -> 1"):
        train(_config(prepared, tmp_path / "run", steps=6, seed=1, batch_size=1, resume=True))
    result = train(_config(prepared, tmp_path / "run", steps=6, resume=True))  # a longer budget trains on
    assert [r["step"] for r in result.history] == [3, 6]


def test_training_defaults_equal_the_demo_profile() -> None:
    """A command run outside the repository trains with params.yaml's values (issue 16 item 6)."""
    import yaml

    from psvdata.config import to_dict
    from psvnet.methods import method_class
    from psvnet.train_config import METHOD_SCHEDULE_KEYS

    section = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text())["train"]
    defaults = to_dict(TrainConfig(prepared="p", out="o"))
    assert {k: (defaults.get(k), v) for k, v in section["common"].items() if defaults.get(k) != v} == {}
    for name in ("psv", "sne", "off"):
        params = to_dict(method_class(name).Config())
        own = {k: v for k, v in section[name].items() if k not in METHOD_SCHEDULE_KEYS}
        assert {k: (params.get(k), v) for k, v in own.items() if params.get(k) != v} == {}, name


def test_resume_state_is_not_rewritten_every_short_epoch(prepared: Path, tmp_path: Path, bn_method: str,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import psvnet.train as train_module

    written: list[str] = []
    real = train_module.save_checkpoint
    monkeypatch.setattr(train_module, "save_checkpoint", lambda path, payload: (written.append(Path(path).name),
                                                                                real(path, payload)))
    result = train(_config(prepared, tmp_path / "run", labels=0.01))  # 1 frame: 6 epochs of one step
    assert len(result.history) == 6 and written == ["last.pt", "model.pt"]  # last.pt once, after the last epoch
    assert torch.load(tmp_path / "run" / "last.pt", weights_only=False)["epoch"] == 6
