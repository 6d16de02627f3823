"""``psvnet seeds``: the PSV-Net rows over seeds on the test split, with paired bootstrap intervals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from click.testing import CliRunner
from prepared_fixture import write_tiny_prepared, write_tiny_psv_params

from psvnet.cli import main


def test_seeds_trains_each_method_and_seed_and_writes_the_intervals(tmp_path: Path) -> None:
    params = write_tiny_psv_params(tmp_path, n_test=3, extra_train="  psvx: {prior_mode: barrier}\n")
    other = write_tiny_prepared(tmp_path / "other", n_train=1, n_test=2, size=(48, 160), seed=5)
    manifest = json.loads((other / "manifest.json").read_text())
    (other / "manifest.json").write_text(json.dumps({**manifest, "dataset": "orfd"}))
    out = tmp_path / "seeds" / "kitti.json"
    result = CliRunner().invoke(main, ["seeds", "--dataset", "kitti", "--seeds", "0,1", "--out", str(out),
                                       "--runs", str(tmp_path / "runs"), "--params", str(params),
                                       "--cross", f"orfd={other}"])
    assert result.exit_code == 0, result.output
    table = json.loads(out.read_text())
    assert table["split"] == "test" and table["seeds"] == [0, 1] and len(table["frames"]) == 3
    assert set(table["methods"]) == {"psv", "psvx"} and set(table["references"]) == {
        "prior", "barrier:psv", "barrier:psvx", "orfd:prior", "orfd:barrier:psv", "orfd:barrier:psvx"}
    for method in ("psv", "psvx"):
        runs = table["methods"][method]["runs"]
        assert [r["seed"] for r in runs] == [0, 1]
        config = json.loads((tmp_path / "runs" / "kitti" / method / "seed1" / "config.json").read_text())
        assert config["seed"] == 1 and config["labels"] == 0.0
        assert all(len(r["heads"]["net2"]["iou"]) == 3 and len(r["cross"]["orfd"]["net2"]["iou"]) == 2 for r in runs)
    names = [c["comparison"] for c in table["comparisons"]]
    assert "psvx Net-II - psv Net-II" in names and "psv Net-II - psv Net-I" in names
    own = next(c for c in table["comparisons"] if c["comparison"] == "psvx Net-II - its barrier cue (no training)")
    cue = np.array(table["references"]["barrier:psvx"]["iou"])  # psvx's own cue (its barrier prior), not psv's
    psvx_net2 = np.array([r["heads"]["net2"]["iou"] for r in table["methods"]["psvx"]["runs"]])
    assert own["mean"] == np.float64((psvx_net2 - cue).mean())
    first = table["comparisons"][0]
    psv_net2 = np.array([r["heads"]["net2"]["iou"] for r in table["methods"]["psv"]["runs"]])
    cells = psv_net2 - np.array(table["references"]["prior"]["iou"])
    assert first["mean"] == np.float64(cells.mean())
    assert cells.min() <= first["low"] <= first["high"] <= cells.max()  # a resampled mean of those cells
    assert first["verdict"] in ("holds", "does not hold", "not established")
    markdown = out.with_suffix(".md").read_text()
    assert "| psvx net2 |" in markdown and "95 % interval" in markdown and "kitti -> orfd" in markdown


def test_seeds_rejects_a_malformed_cross_option(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["seeds", "--dataset", "kitti", "--out", str(tmp_path / "x.json"),
                                       "--cross", "orfd"])
    assert result.exit_code == 2 and "DATASET=PREPARED" in result.output
