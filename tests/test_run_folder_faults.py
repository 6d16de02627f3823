"""One run folder, one run; a resume that means it (issue 28, findings 3, 7, 8).

A training takes ``OUT/.lock`` for the whole run (a second writer fails at once, a stale lock is taken
over, the lock goes on error and on SIGTERM); a fresh training removes the earlier run's files before
writing; evaluate / predict remove their earlier outputs before starting; ``--resume`` refuses another
prior, says when there is nothing to resume, has a step cadence short runs reach, clears leftover
``.tmp`` files and does not duplicate dvclive points.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from prepared_fixture import write_tiny_prepared, write_tiny_prior

from psvdata.errors import DataError
from psvnet.cli import main
from psvnet.methods import METHODS
from psvnet.train import TrainConfig, train

SIZE = (36, 120)
TINY_PSV = {"vertices": 8, "net1_base": 4, "net1_levels": 2, "net2_base": 2, "gcn_hidden": 8, "gcn_blocks": 1,
            "freeze_net1_at": 0.5}
PARAMS = ("train:\n  common: {epochs: 1, steps: null, batch_size: 3, input_size: [36, 120], val_fraction: 0.0,\n"
          "           monitor_frames: 2}\n  psv: {vertices: 8, net1_base: 4, net1_levels: 2, net2_base: 2, "
          "gcn_hidden: 8, gcn_blocks: 1}\n")


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("runfolder")
    prepared = write_tiny_prepared(root / "prepared", n_train=6, n_test=2, size=(48, 160))
    return prepared, write_tiny_prior(prepared, root / "prior.npy")


@pytest.fixture(scope="module")
def params(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("params") / "params.yaml"
    path.write_text(PARAMS)
    return path


@pytest.fixture(scope="module")
def model(data: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("model") / "run"
    train(_config(data, out))
    return out / "model.pt"


def _config(data: tuple[Path, Path], out: Path, **kw: object) -> TrainConfig:
    prepared, prior = data
    values = {"prepared": str(prepared), "out": str(out), "prior": str(prior), "steps": None, "epochs": 1,
              "batch_size": 3, "input_size": SIZE, "params": TINY_PSV, "monitor_frames": 2, "val_fraction": 0.0, **kw}
    return TrainConfig(**values)  # type: ignore[arg-type]


def _cli_train(data: tuple[Path, Path], params: Path, out: Path, *extra: str) -> list[str]:
    prepared, prior = data
    return ["train", "--params", str(params), "--prepared", str(prepared), "--prior", str(prior), "--out", str(out),
            *extra]


def _finished_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# --- A: one writer per run folder ------------------------------------------------------------------------------

def test_second_training_into_a_locked_folder_fails_at_once(data: tuple[Path, Path], params: Path,
                                                             tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        (out / ".lock").write_text(f"{holder.pid}\n")
        result = CliRunner().invoke(main, _cli_train(data, params, out))
        assert result.exit_code == 2, result.output
        assert str(out) in result.output and str(holder.pid) in result.output and "Traceback" not in result.output
        assert not (out / "config.json").exists() and not (out / "model.pt").exists()
        assert (out / ".lock").read_text().strip() == str(holder.pid)  # the holder's lock is left alone
    finally:
        holder.kill()
        holder.wait()


def test_stale_lock_is_taken_over_and_released(data: tuple[Path, Path], params: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    dead = _finished_pid()
    (out / ".lock").write_text(f"{dead}\n")
    result = CliRunner().invoke(main, _cli_train(data, params, out))
    assert result.exit_code == 0, result.output
    assert "stale" in result.output and str(dead) in result.output
    assert (out / "model.pt").is_file() and not (out / ".lock").exists()


def test_lock_is_released_on_error(data: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(METHODS, "tiny", "test_train:TinyMethod")
    out = tmp_path / "run"
    with pytest.raises(FloatingPointError):
        train(_config(data, out, method="tiny", labels=1.0, params={"nan": True}))
    assert out.is_dir() and not (out / ".lock").exists()


def test_lock_is_held_while_training_and_released_on_sigterm(data: tuple[Path, Path], params: Path,
                                                             tmp_path: Path) -> None:
    out = tmp_path / "run"
    psvnet = Path(sys.executable).with_name("psvnet")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    proc = subprocess.Popen([str(psvnet), *_cli_train(data, params, out, "--epochs", "100000")], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "history.csv").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert (out / "history.csv").exists(), "training did not start"
        assert (out / ".lock").read_text().split()[0] == str(proc.pid)
        proc.send_signal(signal.SIGTERM)
        output, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGTERM, output
    assert "Traceback" not in output
    assert not (out / ".lock").exists() and not (out / "model.pt").exists()


# --- B: a fresh training never leaves files of two invocations ------------------------------------------------

def test_failed_training_leaves_no_config_beside_an_older_model(data: tuple[Path, Path], tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run"
    train(_config(data, out))
    old_config = (out / "config.json").read_text()
    # fails before the folder is touched (no prepared folder): the older run stays whole
    with pytest.raises(DataError):
        train(_config(data, out, prepared=str(tmp_path / "absent")))
    assert (out / "model.pt").is_file() and (out / "config.json").read_text() == old_config
    # fails during training: the older run's files were removed before the new config.json was written
    monkeypatch.setitem(METHODS, "tiny", "test_train:TinyMethod")
    with pytest.raises(FloatingPointError):
        train(_config(data, out, method="tiny", labels=1.0, params={"nan": True}))
    assert json.loads((out / "config.json").read_text())["method"] == "tiny"
    assert not (out / "model.pt").exists() and not (out / "last.pt").exists()


def test_damaged_training_frame_fails_before_the_folder_is_touched(tmp_path: Path) -> None:
    from psvdata.io import read_png, write_png
    from psvdata.layout import prepared_frames

    prepared = write_tiny_prepared(tmp_path / "prepared", n_train=6, n_test=1, size=(48, 160))
    prior = write_tiny_prior(prepared, tmp_path / "prior.npy")
    data = (prepared, prior)
    finished = tmp_path / "finished"
    train(_config(data, finished))
    before = {p.name: p.read_bytes() for p in finished.iterdir() if p.is_file()}
    bad = prepared / prepared_frames(prepared, "train")[5].row["label"]
    label = read_png(bad, mode="gray")
    label[10, :5] = 128
    write_png(bad, label)
    # no batch-norm or monitor frames: the frame is first needed inside the epoch loop
    late = {"labels": 1.0, "bn_frames": 0, "monitor_frames": 0}
    fresh = tmp_path / "fresh"
    with pytest.raises(DataError, match="found values 128 x 5") as err:
        train(_config(data, fresh, **late))
    assert str(bad) in str(err.value)
    assert not fresh.exists()  # no config.json or live/ of a run that never started
    with pytest.raises(DataError, match="found values 128 x 5"):
        train(_config(data, finished, **late))
    assert {p.name: p.read_bytes() for p in finished.iterdir() if p.is_file()} == before  # the earlier run whole


# --- C: evaluate / predict leave no earlier result looking current ----------------------------------------------

def test_failed_evaluate_removes_the_earlier_result(data: tuple[Path, Path], model: Path, tmp_path: Path) -> None:
    prepared, _ = data
    metrics = tmp_path / "eval" / "metrics.json"
    args = ["evaluate", "--prepared", str(prepared), "--dataset", "kitti", "--split", "test", "--out", str(metrics),
            "--examples", "1", "--no-diagnose"]
    ok = CliRunner().invoke(main, [*args, "--checkpoint", str(model)])
    assert ok.exit_code == 0, ok.output
    side = [metrics.with_name("metrics_per_image.csv"), metrics.with_name("metrics_pr.csv"),
            metrics.with_name("metrics_history.csv")]
    assert metrics.is_file() and all(p.is_file() for p in side)
    assert any(metrics.with_name("metrics_examples").iterdir())
    broken = tmp_path / "broken.pt"
    broken.write_bytes(model.read_bytes()[:100])  # now unreadable
    bad = CliRunner().invoke(main, [*args, "--checkpoint", str(broken)])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    assert not metrics.exists() and not any(p.exists() for p in side)
    assert not metrics.with_name("metrics_examples").exists()


def test_failed_predict_removes_the_earlier_masks(data: tuple[Path, Path], model: Path, tmp_path: Path) -> None:
    prepared, _ = data
    out = tmp_path / "pred"
    ok = CliRunner().invoke(main, ["predict", "--checkpoint", str(model), "--input", str(prepared), "--out", str(out),
                                   "--split", "test"])
    assert ok.exit_code == 0, ok.output
    (out / "notes.txt").write_text("mine")
    assert list(out.glob("*_mask.png")) and list(out.glob("*_overlay.png"))
    broken = tmp_path / "broken.pt"
    broken.write_bytes(model.read_bytes()[:100])
    bad = CliRunner().invoke(main, ["predict", "--checkpoint", str(broken), "--input", str(prepared), "--out",
                                    str(out), "--split", "test"])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    assert not list(out.glob("*_mask.png")) and not list(out.glob("*_overlay.png"))
    assert not list(out.glob("*_polyline.json"))
    assert (out / "notes.txt").read_text() == "mine"  # files predict does not write are left alone


# --- D: a resume that means it ----------------------------------------------------------------------------------

def test_resume_refuses_another_prior(data: tuple[Path, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    train(_config(data, out, epochs=1))
    other = write_tiny_prior(data[0], tmp_path / "other.npy", seed=5, a=0.5)
    assert not np.array_equal(np.load(other), np.load(data[1]))
    with pytest.raises(DataError, match="prior"):
        train(_config(data, out, epochs=2, resume=True, prior=str(other)))
    # the refused resume wrote nothing: the interrupted run's config stays
    assert json.loads((out / "config.json").read_text())["prior"] == str(data[1])


def test_resume_without_last_pt_says_it_starts_from_scratch(data: tuple[Path, Path], params: Path,
                                                            tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = CliRunner().invoke(main, _cli_train(data, params, out, "--resume"))
    assert result.exit_code == 0, result.output
    assert f"nothing to resume in {out} (no last.pt): starting from scratch" in result.output


def test_short_run_writes_a_resume_state_and_resumes_exactly(data: tuple[Path, Path], tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    import psvnet.train as train_module

    monkeypatch.setattr(train_module, "RESUME_EVERY_STEPS", 4)  # 2 steps per epoch: a resume point every 2 epochs
    straight = tmp_path / "straight"
    train(_config(data, straight, epochs=4))
    out = tmp_path / "run"
    real = train_module._Run.epoch

    def interrupted(self: train_module._Run, model: torch.nn.Module, epoch: int) -> dict:
        if epoch == 3:
            raise KeyboardInterrupt
        return real(self, model, epoch)

    monkeypatch.setattr(train_module._Run, "epoch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(_config(data, out, epochs=4))
    monkeypatch.setattr(train_module._Run, "epoch", real)
    assert torch.load(out / "last.pt", weights_only=False)["epoch"] == 2  # written mid-run, not only at the end
    assert not (out / ".lock").exists()
    leftover = out / ".last.pt.abc123.pt.tmp"  # what a kill -9 during a checkpoint write leaves
    leftover.write_bytes(b"\0" * 1000)
    result = train(_config(data, out, epochs=4, resume=True))
    assert [r["epoch"] for r in result.history] == [1, 2, 3, 4]
    assert not leftover.exists()
    a = torch.load(straight / "model.pt", weights_only=False)["state_dict"]
    b = torch.load(out / "model.pt", weights_only=False)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    # dvclive: epoch 3 was logged before the interruption and again after the resume; one point each
    steps = [int(r["step"]) for r in csv.DictReader((out / "live" / "plots" / "metrics" / "train" / "loss.tsv").open(),
                                                    delimiter="\t")]
    assert steps == sorted(set(steps)), steps
