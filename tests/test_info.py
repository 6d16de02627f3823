"""Checkpoints that travel: provenance recorded by save_checkpoint, ``psvnet info``, and clear messages for
checkpoints of another format (format 1 still loads)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner
from tinypsv import write_tiny_psv

import psvnet
from psvdata.errors import DataError
from psvnet.checkpoint import FORMAT, git_revision, info, load_checkpoint, load_method
from psvnet.cli import main


def _prepared(folder: Path) -> Path:
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_text(json.dumps({
        "dataset": "kitti", "root": "/data/raw/kitti_road", "psvdata_version": "0.1.0",
        "parameters": {"depth_source": "velodyne", "densify": "linear", "horizon_mask": True},
        "counts": {"test": 72, "train": 217}, "labelled": {"test": 72, "train": 217}, "frames": 289,
    }))
    return folder


def _run(tmp_path: Path) -> Path:
    """A run directory as psvnet train leaves it (model.pt with history) plus an evaluation elsewhere."""
    run = tmp_path / "runs" / "kitti" / "psv" / "labels_0"
    ckpt = write_tiny_psv(run / "model.pt", train_config={"prepared": str(_prepared(tmp_path / "prep")),
                                                         "split": "train", "epochs": 2},
                          history=[{"epoch": 1, "loss": 0.9}, {"epoch": 2, "loss": 0.5, "train_iou": 0.71}])
    evals = tmp_path / "evals" / "kitti" / "psv" / "labels_0"
    evals.mkdir(parents=True)
    (evals / "metrics.json").write_text(json.dumps({
        "checkpoint": str(ckpt), "test_dataset": "kitti", "split": "test", "head": "net2", "data_source": "real",
        "n_images": 72, "per_image": {"iou": {"mean": 0.72, "std": 0.04, "n": 72}}, "pooled": {"iou": 0.7},
        "kitti": {"perspective": {"maxF": 0.83}, "bev": {"maxF": 0.8}}}))
    other = tmp_path / "evals" / "other"
    other.mkdir()
    (other / "metrics.json").write_text(json.dumps({"checkpoint": str(tmp_path / "another.pt"), "split": "x"}))
    return ckpt


def test_checkpoint_records_provenance_and_info_collects_metrics(tmp_path: Path) -> None:
    ckpt = _run(tmp_path)
    raw = load_checkpoint(ckpt)
    assert raw["format"] == FORMAT == 2 and raw["torch_version"] == torch.__version__ and raw["saved_at"]
    assert raw["data"]["raw_root"] == "/data/raw/kitti_road" and raw["data"]["convert"]["densify"] == "linear"
    record = info(ckpt, tmp_path / "evals")
    assert record["method"] == "psv" and record["input_size"] == [32, 96] and record["prior"]["shape"] == [32, 96]
    assert record["method_params"]["vertices"] == 12 and record["train_config"]["epochs"] == 2
    assert record["git_rev"] and record["data"]["counts"] == {"test": 72, "train": 217}
    assert record["training"] == {"epoch": 2, "loss": 0.5, "train_iou": 0.71}
    (evaluation,) = record["evaluations"]  # the one scoring another checkpoint is left out
    assert evaluation["miou"] == 0.72 and evaluation["maxF_bev"] == 0.8 and evaluation["data_source"] == "real"

    result = CliRunner().invoke(main, ["info", str(ckpt), "--evals", str(tmp_path / "evals")])
    assert result.exit_code == 0, result.output
    for text in ("psv", "[32, 96]", "/data/raw/kitti_road", "train_iou 0.7100", "mIoU 0.7200", "git "):
        assert text in result.output
    as_json = CliRunner().invoke(main, ["info", str(ckpt), "--json", "--evals", str(tmp_path / "nowhere")])
    assert as_json.exit_code == 0 and json.loads(as_json.output)["evaluations"] == []


def test_info_reads_history_csv_of_the_run_directory(tmp_path: Path) -> None:
    ckpt = write_tiny_psv(tmp_path / "model.pt")
    (tmp_path / "history.csv").write_text("epoch,loss,train_iou\n1,0.8,\n2,0.4,0.66\n")
    assert info(ckpt)["training"] == {"epoch": 2.0, "loss": 0.4, "train_iou": 0.66}
    assert info(ckpt)["data"] is None  # no prepared folder recorded


def test_format_1_checkpoints_still_load(tmp_path: Path) -> None:
    path = write_tiny_psv(tmp_path / "new.pt")
    old = torch.load(path, weights_only=False)
    for key in ("torch_version", "saved_at", "data"):
        del old[key]
    old["format"] = 1
    torch.save(old, tmp_path / "old.pt")
    method, ckpt = load_method(tmp_path / "old.pt")
    assert ckpt["format"] == 1 and ckpt["data"] is None and ckpt["saved_at"] is None
    assert info(tmp_path / "old.pt")["format"] == 1


@pytest.mark.parametrize("content, expected", [
    ({"format": 0, "method": "psv", "psvnet_version": "0.0.1", "git_rev": "abc123"},
     r"format 0 written by psvnet 0\.0\.1, git abc123, an older format \(re-train"),
    ({"format": 7, "method": "psv"}, r"format 7 .*a newer format \(upgrade psvnet"),
    ({"model": {}}, r"a dict without format"),
    ([1, 2, 3], r"found a list"),
])
def test_other_formats_give_a_clear_message(tmp_path: Path, content, expected: str) -> None:
    path = tmp_path / "c.pt"
    torch.save(content, path)
    with pytest.raises(DataError, match=expected):
        load_checkpoint(path)
    result = CliRunner().invoke(main, ["info", str(path)])
    assert result.exit_code == 2 and "Traceback" not in result.output and "c.pt: expected" in result.output


def test_git_revision_is_the_source_tree_s(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # training from another folder (not a git repository) still records the code's rev
    ckpt = write_tiny_psv(tmp_path / "model.pt")
    source = git_revision(Path(psvnet.__file__).resolve().parent)
    assert load_checkpoint(ckpt)["git_rev"].split("-")[0] == source.split("-")[0]
