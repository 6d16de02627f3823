"""``psvnet evaluate`` on a tiny prepared folder with a deterministic fake method."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from test_evaluate_fixture import (
    KITTI_P2,
    KITTI_R0,
    KITTI_TR_CAM_TO_ROAD,
    register_fake,
    write_checkpoint,
    write_prepared,
)

from psvdata.errors import DataError
from psvdata.io import read_png, write_png
from psvnet.cli import main
from psvnet.evaluate import (
    BevScorer,
    EvaluateConfig,
    evaluate,
    side_paths,
)
from psvnet.metrics import kitti_scores, threshold_counts
from psvnet.resample import crop_box, to_label_size, to_original


@pytest.fixture
def fake(monkeypatch):
    register_fake(monkeypatch)


def test_to_label_size_resize_and_bottom_crop():
    prob = np.array([[0.0, 1.0], [1.0, 0.0]], np.float32)
    up = to_label_size(prob, (4, 4), (2, 2), "resize")
    assert up.shape == (4, 4)
    # bilinear with half-pixel centres: corners keep the input values, inner pixels mix 3:1
    assert up[0, 0] == pytest.approx(0.0) and up[0, 3] == pytest.approx(1.0)
    assert up[1, 1] == pytest.approx(0.75 * 0.75 * 0 + 2 * 0.75 * 0.25 * 1 + 0.25 * 0.25 * 0)
    # ORFD-like 9x16 frame, network of aspect 1:4 -> bottom band of 4 rows fed; rows above are 0
    band = to_label_size(np.ones((2, 8), np.float32), (9, 16), (2, 8), "bottom_crop")
    assert band[:5].max() == 0.0 and band[5:].min() == 1.0
    with pytest.raises(ValueError, match="input size"):
        to_label_size(np.ones((3, 3)), (4, 4), (2, 2), "resize")


def test_polyline_to_the_original_size():
    poly = np.array([[0.0, 0.0], [7.0, 1.0]])
    bottom = crop_box(9, 16, (2, 8), "bottom_crop")
    assert to_original(poly, (2, 8), bottom).tolist() == [[0.5, 5.5], [14.5, 7.5]]
    assert to_original(poly, (2, 8), crop_box(4, 16, (2, 8), "resize")).tolist() == [[0.5, 0.5], [14.5, 2.5]]


def test_evaluate_writes_exact_metrics(tmp_path, fake):
    prepared = write_prepared(tmp_path / "prep", n_test=3, size=(8, 12))
    ckpt = write_checkpoint(tmp_path / "model.pt", input_size=(8, 12), dataset="kitti", label_fraction=0.3)
    out = tmp_path / "eval" / "metrics.json"
    result = evaluate(ckpt, prepared, "kitti", out, EvaluateConfig(examples=2))
    # the fake method is exact on these frames: every valid pixel right
    assert result["n_images"] == 3
    assert result["per_image"]["iou"] == {"mean": 1.0, "std": 0.0, "n": 3}
    assert result["pooled"]["accuracy"] == 1.0
    assert result["kitti"]["perspective"]["maxF"] == pytest.approx(1.0)
    assert result["kitti"]["bev"] is None  # no KITTI calib in these frames
    assert (result["method"], result["train_dataset"], result["test_dataset"]) == ("fake", "kitti", "kitti")
    assert result["label_fraction"] == 0.3 and result["split"] == "test"
    assert json.loads(out.read_text()) == result
    per_image = pd.read_csv(side_paths(out)["per_image"])
    assert per_image["frame"].tolist() == ["f_000000", "f_000001", "f_000002"]
    # frame 0: ground from row 4 (rows 4..7 of 12 columns), top row ignored -> tp 48, tn 36
    assert per_image.loc[0, ["tp", "fp", "fn", "tn"]].tolist() == [48, 0, 0, 36]
    assert per_image.loc[1, ["tp", "fp", "fn", "tn"]].tolist() == [36, 0, 0, 48]
    pr = pd.read_csv(side_paths(out)["pr"])
    assert len(pr) == 256 and pr["recall_perspective"].iloc[0] == 1.0
    examples = out.parent / result["examples_dir"]
    assert sorted(p.name for p in examples.iterdir()) == sorted(
        f"f_00000{i}{s}" for i in range(2) for s in ("_rgb.png", "_normals.png", "_prob.png", "_label.png", ".json"))
    example = json.loads((examples / "f_000000.json").read_text())
    assert len(example["polyline"]) == 5 and example["polyline"][0] == [0.0, 3.5]
    assert read_png(examples / "f_000000_prob.png", mode="gray")[7].tolist() == [255] * 12


def test_head_and_cross_dataset_fit(tmp_path, fake):
    prepared = write_prepared(tmp_path / "prep", n_test=2, size=(8, 12))
    ckpt = write_checkpoint(tmp_path / "model.pt", input_size=(8, 12))
    net1 = evaluate(ckpt, prepared, "kitti", tmp_path / "net1.json", EvaluateConfig(head="net1"))
    net2 = evaluate(ckpt, prepared, "kitti", tmp_path / "net2.json", EvaluateConfig())
    assert net2["head"] is None  # the fake method has no named default head
    assert net1["head"] == "net1"
    # net1 drops the left third of the ground: recall 2/3, precision 1
    assert net1["pooled"]["recall"] == pytest.approx(2 / 3)
    assert net1["pooled"]["precision"] == 1.0
    assert net1["per_image"]["iou"]["mean"] < net2["per_image"]["iou"]["mean"]
    # 16:9-like test frames (12x16) on a network of input (2, 8): bottom band of 4 rows is fed and the
    # rows above are predicted non-navigable, so the ground between row 6 and row 8 is missed
    orfd = write_prepared(tmp_path / "orfd", n_test=1, size=(12, 16))
    wide = write_checkpoint(tmp_path / "wide.pt", input_size=(2, 8), dataset="kitti")
    crop = evaluate(wide, orfd, "orfd", tmp_path / "orfd.json", EvaluateConfig(fit="bottom_crop"))
    assert crop["fit"] == "bottom_crop" and crop["train_dataset"] == "kitti" and crop["test_dataset"] == "orfd"
    counts = pd.read_csv(side_paths(tmp_path / "orfd.json")["per_image"]).iloc[0]
    assert [counts.tp, counts.fp, counts.fn] == [4 * 16, 0, 2 * 16]


def test_cli_evaluate_with_params(tmp_path, fake):
    prepared = write_prepared(tmp_path / "prep", n_test=2, size=(8, 12))
    ckpt = write_checkpoint(tmp_path / "model.pt", input_size=(2, 6), label_fraction=0.0)
    params = tmp_path / "params.yaml"
    params.write_text("evaluate:\n  batch_size: 1\n  head: net1\n  data_source: synthetic\n")
    out = tmp_path / "m.json"
    res = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ckpt), "--prepared", str(prepared), "--dataset",
                                    "kitti", "--out", str(out), "--params", str(params), "--head", "net2"])
    assert res.exit_code == 0, res.output
    metrics = json.loads(out.read_text())
    assert metrics["head"] == "net2" and metrics["data_source"] == "synthetic"
    assert metrics["config"]["batch_size"] == 1
    assert metrics["per_image"]["iou"]["mean"] == pytest.approx((1.0 + 0.75) / 2)  # resized in and out: blur
    params.write_text("evaluate:\n  batchsize: 1\n")
    res = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ckpt), "--prepared", str(prepared), "--dataset",
                                    "kitti", "--out", str(out), "--params", str(params)])
    assert res.exit_code == 2 and "batchsize" in res.output and "Traceback" not in res.output


def test_bad_inputs(tmp_path, fake):
    prepared = write_prepared(tmp_path / "prep", n_test=1)
    with pytest.raises(DataError, match="no such file"):
        evaluate(tmp_path / "missing.pt", prepared, "kitti", tmp_path / "m.json")
    ckpt = write_checkpoint(tmp_path / "model.pt")
    with pytest.raises(DataError, match="val"):
        evaluate(ckpt, prepared, "kitti", tmp_path / "m.json", EvaluateConfig(split="val"))
    # a label whose size differs from its image's: the error names the file and both shapes
    write_png(prepared / "test" / "label" / "f_000000.png", np.zeros((5, 7), np.uint8))
    with pytest.raises(DataError, match=r"f_000000\.png.*\(8, 12\).*\(5, 7\)"):
        evaluate(ckpt, prepared, "kitti", tmp_path / "m.json")


def test_unlabelled_split_writes_examples_only(tmp_path, fake):
    prepared = write_prepared(tmp_path / "prep", n_test=2, labelled=False, split="train")
    ckpt = write_checkpoint(tmp_path / "model.pt")
    result = evaluate(ckpt, prepared, "indoor", tmp_path / "m.json", EvaluateConfig(split="train", examples=1))
    assert result["n_images"] == 0 and result["n_unlabelled"] == 2 and result["per_image"] is None
    assert (tmp_path / "m_examples" / "f_000000_prob.png").is_file()
    assert not (tmp_path / "m_examples" / "f_000000_label.png").exists()


def test_bev_scores_weight_the_far_field(tmp_path, fake):
    calib = {"P2": np.array(KITTI_P2), "R0_rect": np.array(KITTI_R0), "Tr_cam_to_road": np.array(KITTI_TR_CAM_TO_ROAD)}
    h, w = 375, 1242
    label = np.zeros((h, w), np.uint8)
    label[200:] = 1
    label[:20] = 255
    near = label.astype(np.float32)
    near[:260] = 0.0  # only the road nearer than image row 260 is found
    scorer = BevScorer()
    exact = scorer(calib, label.astype(np.float32), label)
    assert kitti_scores(exact)["maxF"] == pytest.approx(1.0)
    # BEV cells whose pixel falls outside the image are ignored: fewer than 800 x 400 cells are counted
    assert exact[0, 0] > 0 and exact[0, 0] + exact[0, 1] < 800 * 400
    persp = threshold_counts(near, label)[128]
    bev = scorer(calib, near, label)[128]
    recall_persp, recall_bev = persp[0] / (persp[0] + persp[2]), bev[0] / (bev[0] + bev[2])
    # 260..374 is 115 of the 175 road rows in the image but only the near few metres of the 40 m BEV
    assert recall_persp == pytest.approx(115 / 175)
    assert recall_bev < 0.5 * recall_persp


def test_evaluate_scores_bev_when_calib_allows(tmp_path, fake):
    prepared = write_prepared(tmp_path / "prep", n_test=1, size=(375, 1242), kitti_calib=True)
    ckpt = write_checkpoint(tmp_path / "model.pt", input_size=(375, 1242))
    result = evaluate(ckpt, prepared, "kitti", tmp_path / "m.json")
    assert result["kitti"]["bev"]["maxF"] == pytest.approx(1.0)
    assert result["kitti"]["bev"]["AP"] == pytest.approx(1.0)
    pr = pd.read_csv(tmp_path / "m_pr.csv")
    assert {"precision_bev", "recall_bev", "precision_perspective"} <= set(pr.columns)
    no_bev = evaluate(ckpt, prepared, "kitti", tmp_path / "n.json", EvaluateConfig(kitti_bev=False))
    assert no_bev["kitti"]["bev"] is None


def test_truth_labels_score_an_unlabelled_split(tmp_path, fake):
    """``--truth``: the synthetic INDOOR frames carry no prepared labels; the generator's exact labels
    (``<group>/<stem>_label.png`` of ``truth.json``) score them, matched by the prepared frame's name."""
    from test_evaluate_fixture import scene

    from psvdata.io import write_json

    prepared = write_prepared(tmp_path / "prep", n_test=2, labelled=False, split="train")
    truth = tmp_path / "truth"
    for i in range(2):
        _, label = scene(8, 12, 4, shift=i % 2)
        wrong = label.copy()
        wrong[label != 255] = 1 - label[label != 255] if i == 1 else label[label != 255]  # frame 1: inverted
        write_png(truth / "f" / f"{i:06d}_label.png", wrong)
    write_json(truth / "truth.json", {"frames": ["f/000000", "f/000001"]})
    ckpt = write_checkpoint(tmp_path / "model.pt")
    out = tmp_path / "m.json"
    result = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ckpt), "--prepared", str(prepared),
                                       "--dataset", "indoor", "--split", "train", "--truth", str(truth),
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    metrics = json.loads(out.read_text())
    assert metrics["n_images"] == 2 and metrics["labels_from"] == str(truth)
    per_image = pd.read_csv(side_paths(out)["per_image"])
    assert per_image["iou"].tolist() == [1.0, 0.0]  # the fake is exact: right on frame 0, all wrong on frame 1
    bad = truth / "f" / "000001_label.png"
    write_png(bad, np.full((8, 12), 7, np.uint8))  # a value outside 0 / 1 / 255: the prepared labels' check
    refused = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ckpt), "--prepared", str(prepared),
                                        "--dataset", "indoor", "--split", "train", "--truth", str(truth),
                                        "--out", str(out)])
    assert refused.exit_code == 2 and str(bad) in refused.output and "values 7 x 96" in refused.output
    bad.unlink()
    missing = CliRunner().invoke(main, ["evaluate", "--checkpoint", str(ckpt), "--prepared", str(prepared),
                                        "--dataset", "indoor", "--split", "train", "--truth", str(truth),
                                        "--out", str(out)])
    assert missing.exit_code == 2 and "none for f_000001" in missing.output and not out.exists()
