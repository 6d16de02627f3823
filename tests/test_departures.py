"""``psvnet departures``: each departure from the paper, one at a time, trained and scored on validation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from prepared_fixture import write_tiny_psv_params

from psvnet.cli import main
from psvnet.departures import DEPARTURES, PAPER


def test_departures_train_each_setting_and_write_the_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    params = write_tiny_psv_params(tmp_path)
    out = tmp_path / "departures" / "kitti.json"
    import psvdata.layout
    import psvnet.data

    opened: list[str] = []  # every split any loader opens: the test split must never be one of them
    real = psvdata.layout.prepared_frames
    monkeypatch.setattr(psvnet.data, "prepared_frames", lambda root, split: opened.append(split) or real(root, split))
    result = CliRunner().invoke(main, ["departures", "--dataset", "kitti", "--out", str(out), "--runs",
                                       str(tmp_path / "runs"), "--params", str(params), "--only", PAPER,
                                       "--only", "prior log-odds", "--only", "barrier prior (per-frame"])
    assert result.exit_code == 0, result.output
    assert opened and set(opened) == {"train"}
    table = json.loads(out.read_text())
    wanted = (PAPER, "log-odds", "barrier prior (per-frame")
    assert [r["departure"] for r in table["rows"]] == [n for n in DEPARTURES if any(w in n for w in wanted)]
    val = json.loads((tmp_path / "runs" / "kitti" / "0" / "seed0" / "config.json").read_text())["val_frames"]
    assert table["split"] == "validation" and table["val_frames"] == val and table["labels_consumed"] == 2
    scored = json.loads((tmp_path / "runs" / "kitti" / "0" / "seed0" / "eval_net2.json").read_text())
    assert scored["n_images"] == 2 and scored["config"]["frames"] == val
    assert set(table["references"]) == {"prior", "geometric", "barrier", "init"}
    folder = {name: tmp_path / "runs" / "kitti" / str(i) / "seed0" for i, name in enumerate(DEPARTURES)}
    barrier_row = next(n for n in DEPARTURES if "barrier prior (per-frame" in n)
    barrier = json.loads((folder[barrier_row] / "config.json").read_text())
    assert barrier["method_params"]["prior_mode"] == "barrier"
    assert {"net1", "net2", "net2_target", "barrier", "frame_prior"} <= set(table["rows"][2]["stages"])
    assert 0.0 <= table["prior_miou"] <= 1.0 and all(0.0 <= r["net2"] <= 1.0 for r in table["rows"])
    assert abs(table["rows"][0]["net1_gain"] - (table["rows"][0]["net1"] - table["prior_miou"])) < 1e-12
    undone = json.loads((folder[next(n for n in DEPARTURES if "log-odds" in n)] / "config.json").read_text())
    assert undone["method_params"]["prior_offset"] is False
    row = table["rows"][0]
    net2 = json.loads((tmp_path / "runs" / "kitti" / "0" / "seed0" / "eval_net2.json").read_text())
    assert row["net2_pairwise_iou"] == net2["diagnostics"]["pairwise_iou_pred"]
    assert row["net1_obstacles_navigable"] is None or 0.0 <= row["net1_obstacles_navigable"] <= 1.0
    markdown = out.with_suffix(".md").read_text()
    assert "| setting |" in markdown and "Net-II pairwise" in markdown and "| net2_target |" in markdown


def test_departures_only_adds_rows_to_an_earlier_table(tmp_path: Path) -> None:
    """``--only`` trains the named rows and keeps the earlier table's other rows and references."""
    params = write_tiny_psv_params(tmp_path)
    out = tmp_path / "kitti.json"
    args = ["departures", "--dataset", "kitti", "--out", str(out), "--runs", str(tmp_path / "runs"), "--params",
            str(params)]
    assert CliRunner().invoke(main, args + ["--only", PAPER]).exit_code == 0
    first = json.loads(out.read_text())
    start = next(n for n in DEPARTURES if "barrier start" in n)
    result = CliRunner().invoke(main, args + ["--only", "barrier start"])
    assert result.exit_code == 0, result.output
    table = json.loads(out.read_text())
    assert [r["departure"] for r in table["rows"]] == [PAPER, start]
    assert table["rows"][0] == first["rows"][0] and table["references"] == first["references"]
    assert table["rows"][1]["override"] == {"prior_mode": "barrier", "net2_init": "barrier", "target_gap": 4}


def test_departures_score_kitti_runs_on_orfds_labelled_train_and_val_frames(tmp_path: Path) -> None:
    """``--transfer``: each KITTI run's Net-II is also scored on ORFD's train + val frames, never its test split."""
    import pandas as pd
    from prepared_fixture import write_tiny_prepared

    from psvdata.io import write_json

    params = write_tiny_psv_params(tmp_path)
    orfd = write_tiny_prepared(tmp_path / "orfd", n_train=2, n_test=3, size=(36, 64), seed=5)
    index = pd.read_csv(orfd / "index.csv")
    index.loc[index["split"] == "test", "split"] = "val"  # ORFD's layout: train / val / test
    index.to_csv(orfd / "index.csv", index=False)
    write_json(orfd / "manifest.json", {**json.loads((orfd / "manifest.json").read_text()), "dataset": "orfd"})
    out = tmp_path / "kitti.json"
    args = ["departures", "--dataset", "kitti", "--out", str(out), "--runs", str(tmp_path / "runs"), "--params",
            str(params), "--only", PAPER, "--transfer", str(orfd)]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    row = json.loads(out.read_text())["rows"][0]
    scored = json.loads((tmp_path / "runs" / "kitti" / "0" / "seed0" / "eval_transfer.json").read_text())
    assert scored["n_images"] == 5 and scored["config"]["split"] == "train,val"
    assert scored["config"]["fit"] == "bottom_crop"
    assert row["transfer"] == scored["per_image"]["iou"]["mean"] and row["per_seed"][0]["transfer_frames"] == 5
    assert "kitti -> orfd mIoU" in out.with_suffix(".md").read_text()
    refused = CliRunner().invoke(main, [*args[:2], "cityscapes", *args[3:]])
    assert refused.exit_code == 2 and "transfer check exists for kitti only" in refused.output
