"""Unlabelled frames are first-class (issue 17, item 5): a KITTI road tree whose training frames partly lack
GT and whose frames mix depth sources converts into one prepared folder, and PSV-Net trains on several splits."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from prepared_fixture import write_tiny_prior
from tinytrees import write_tiny_kitti

from psvdata.check import check_raw
from psvdata.cli import main as psvdata_main
from psvdata.convert import convert, make_config, plan
from psvdata.errors import ConfigError, DataError
from psvdata.layout import load_index, load_manifest, prepared_frames
from psvdata.readers.kitti import KittiRoad
from psvnet.data import PreparedDataset
from psvnet.train import TrainConfig, train

UNLABELLED = ("um_000001", "um_000004", "umm_000002", "umm_000005")  # training frames without road GT
NO_SCAN = ("um_000002", "um_000004", "umm_000001")  # training frames with depth_u16 only
TESTING = {"um_000100": "um_000000", "um_000101": "um_000003", "umm_000100": "umm_000000"}  # new <- copied from
TINY_PSV = {"vertices": 8, "net1_base": 4, "net1_levels": 2, "net2_base": 2, "gcn_hidden": 8, "gcn_blocks": 1}
OPTIONS = ["--no-gt", "--depth-source", "auto", "--include-testing", "--densify", "nearest"]


def _mixed_tree(root: Path) -> Path:
    """The real layout: 6 training frames per category, 4 of them without GT, 3 without a scan (all have
    ``depth_u16``), and 3 velodyne-free testing frames (indices of their own, so names are unique)."""
    write_tiny_kitti(root, n_per_cat=6, size=(48, 160), n_testing=0, depth_u16=True)
    training, testing = root / "training", root / "testing"
    for stem in UNLABELLED:
        cat, _, idx = stem.partition("_")
        for kind in ("road", "lane"):
            (training / "gt_image_2" / f"{cat}_{kind}_{idx}.png").unlink(missing_ok=True)
    for stem in NO_SCAN:
        (training / "velodyne" / f"{stem}.bin").unlink()
    for new, old in TESTING.items():
        for folder, suffix in (("image_2", ".png"), ("calib", ".txt"), ("depth_u16", ".png")):
            (testing / folder).mkdir(parents=True, exist_ok=True)
            shutil.copyfile(training / folder / f"{old}{suffix}", testing / folder / f"{new}{suffix}")
    return root


@pytest.fixture(scope="module")
def mixed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(raw tree, prepared folder converted through the CLI with --no-gt --depth-source auto)."""
    base = tmp_path_factory.mktemp("unlabelled")
    raw, out = _mixed_tree(base / "kitti"), base / "prepared"
    result = CliRunner().invoke(psvdata_main, ["convert", "kitti", "--root", str(raw), "--out", str(out),
                                               "--jobs", "1", "--quiet", *OPTIONS])
    assert result.exit_code == 0, result.output
    return raw, out


@pytest.fixture(scope="module")
def prior(mixed: tuple[Path, Path]) -> Path:
    return write_tiny_prior(mixed[1], mixed[1].parent / "prior.npy")


def test_missing_gt_is_still_an_error_by_default(tmp_path: Path) -> None:
    raw = _mixed_tree(tmp_path / "kitti")
    with pytest.raises(DataError) as exc:
        convert("kitti", raw, tmp_path / "p", make_config("kitti", {"depth_source": "auto"}), progress=False)
    gt_names = {"{0}_road_{2}.png".format(*stem.partition("_")) for stem in UNLABELLED}
    assert Path(exc.value.path).name in gt_names and "no such file" in str(exc.value) and "--no-gt" in str(exc.value)
    no_cli = CliRunner().invoke(psvdata_main, ["convert", "cityscapes", "--root", str(raw), "--out",
                                               str(tmp_path / "c"), "--no-gt"])
    assert no_cli.exit_code == 2 and "kitti and orfd only" in no_cli.output


def test_unlabelled_training_frames_land_in_train(mixed: tuple[Path, Path], tmp_path: Path) -> None:
    raw, out = mixed
    index = load_index(out)
    rows = {(r["split"], r["frame"]): r for r in index.to_dict("records")}
    assert {f for s, f in rows if s == "benchmark"} == set(TESTING)
    for stem in UNLABELLED:
        row = rows[("train", stem)]
        assert not row["has_label"] and row["label"] == "" and row["src_label"] == ""
        assert not (out / "train" / "label" / f"{stem}.png").exists()
    labelled = index[index.has_label.astype(bool)]
    assert set(labelled.frame) == {f.frame for f in KittiRoad(raw).frames("training")} - set(UNLABELLED)
    assert not index[index.split == "benchmark"].has_label.any() and index[index.split == "test"].has_label.all()
    manifest = load_manifest(out)
    assert manifest["labelled"] == {"test": 2, "train": 6} and manifest["counts"] == {"benchmark": 3, "test": 2,
                                                                                       "train": 10}
    # the test split is drawn from the labelled frames only: the same as for the tree without unlabelled frames
    labelled_only = shutil.copytree(raw, tmp_path / "kitti")
    for stem in UNLABELLED:
        (labelled_only / "training" / "image_2" / f"{stem}.png").unlink()
    planned = plan("kitti", KittiRoad(labelled_only), make_config("kitti"))
    assert set(index[index.split == "test"].frame) == {j.frame.frame for j in planned if j.split == "test"}


def test_depth_source_auto_is_per_frame_and_traceable(mixed: tuple[Path, Path]) -> None:
    raw, out = mixed
    raws = {(f.split, f.frame): f for s in ("training", "testing") for f in KittiRoad(raw).frames(s)}
    expected = {"velodyne": 0, "depth_u16": 0}
    for frame in prepared_frames(out):
        split, name = frame.row["split"], frame.frame
        src = raws[("testing" if split == "benchmark" else "training", name)]
        source = "depth_u16" if split == "benchmark" or name in NO_SCAN else "velodyne"
        expected[source] += 1
        assert frame.calib()["depth_source"] == source, (split, name)
        assert frame.row["src_depth"] == f"{src.split}/{source}/{name}{'.png' if source == 'depth_u16' else '.bin'}"
        u16 = np.allclose(frame.depth(), src.depth_u16(), atol=1 / 256)  # training frames have both sources
        assert u16 == (source == "depth_u16"), (split, name)
    assert load_manifest(out)["depth_sources"] == expected == {"velodyne": 9, "depth_u16": 6}
    record = json.loads((out / "records" / "train" / "um_000002.json").read_text())
    assert record["row"]["src_depth"] == "training/depth_u16/um_000002.png"


def test_check_follows_auto_and_no_gt(mixed: tuple[Path, Path], tmp_path: Path) -> None:
    config = make_config("kitti", {"depth_source": "auto", "require_gt": False, "include_testing": True})
    assert check_raw("kitti", mixed[0], config, progress=False).ok
    raw = shutil.copytree(mixed[0], tmp_path / "kitti")
    (raw / "training" / "depth_u16" / "um_000002.png").unlink()
    report = check_raw("kitti", raw, config, progress=False)
    assert [(p.kind, Path(p.path).name) for p in report.problems] == [("missing", "um_000002.png")]
    assert "no depth_u16 (or a velodyne scan)" in report.problems[0].message


def test_dataset_reads_several_splits_in_order(mixed: tuple[Path, Path]) -> None:
    out = mixed[1]
    data = PreparedDataset(out, "train,benchmark", (24, 80))
    names = [(f.row["split"], f.frame) for f in data.frames]
    assert names == [("train", f.frame) for f in prepared_frames(out, "train")] + [
        ("benchmark", f) for f in sorted(TESTING)]
    for bad in ("train,train", "train,", ""):
        with pytest.raises(ConfigError):
            PreparedDataset(out, bad, (24, 80))
    with pytest.raises(DataError, match="val"):
        PreparedDataset(out, "train,val", (24, 80))


def _train(mixed: tuple[Path, Path], prior: Path, out: Path, labels: float, val_fraction: float) -> tuple[dict, dict]:
    """Train tiny PSV-Net on ``train,benchmark`` for one epoch: (resolved config, training summary) of model.pt."""
    config = TrainConfig(prepared=str(mixed[1]), out=str(out), method="psv", labels=labels, split="train,benchmark",
                         steps=None, epochs=1, batch_size=7, input_size=(24, 80), prior=str(prior), params=TINY_PSV,
                         val_fraction=val_fraction, monitor_frames=2, bn_frames=0)
    result = train(config)
    assert result.trained
    ckpt = torch.load(result.model, weights_only=False)
    return ckpt["train_config"], ckpt["training"]


def test_psv_trains_on_every_frame_of_both_splits_at_zero_labels(mixed: tuple[Path, Path], prior: Path,
                                                                  tmp_path: Path) -> None:
    run, summary = _train(mixed, prior, tmp_path / "run0", 0.0, 0.0)
    assert run["n_frames"] == 13 and summary["frames"] == 13  # 10 train (4 of them unlabelled) + 3 benchmark
    assert run["trains_on"] == "all" and run["labelled_frames"] == [] and summary["steps"] == 2


def test_labelled_fraction_draws_only_labelled_frames(mixed: tuple[Path, Path], prior: Path, tmp_path: Path) -> None:
    out = mixed[1]
    labelled = {f.frame for f in prepared_frames(out, "train") if f.has_label}
    run, summary = _train(mixed, prior, tmp_path / "run30", 0.3, 0.2)
    val, picked = set(run["val_frames"]), set(run["labelled_frames"])
    assert len(val) == 1 and val <= labelled  # round(0.2 * 6) of the 6 labelled frames
    assert len(picked) == 2 and picked <= labelled - val  # round(0.3 * 5), never an unlabelled frame
    assert summary["frames"] == 12  # PSV-Net trains on every frame but the validation one
