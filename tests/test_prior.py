"""``psvdata prior``: label prior (analytic), seeded draw, resizing, parametric prior, outputs and CLI."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from psvdata.cli import main
from psvdata.errors import DataError
from psvdata.io import read_png, write_png, write_text
from psvdata.layout import INDEX_COLUMNS
from psvdata.prior import PriorConfig, label_prior, make_prior, parametric_prior


def _prepared(root, labels, split="train"):
    """A prepared folder holding only labels (all the prior reads) and its index."""
    rows = []
    for i, label in enumerate(labels):
        frame = f"f{i:02d}"
        write_png(root / split / "label" / f"{frame}.png", label)
        row = dict.fromkeys(INDEX_COLUMNS, "")
        row |= {"frame": frame, "split": split, "has_label": True, "height": label.shape[0],
                "width": label.shape[1], "label": f"{split}/label/{frame}.png"}
        rows.append(row)
    write_text(root / "index.csv", pd.DataFrame(rows, columns=list(INDEX_COLUMNS)).to_csv(index=False))
    return root


def test_label_prior_analytic(tmp_path):
    a = np.array([[1, 0], [1, 255]], np.uint8)
    b = np.array([[1, 1], [0, 255]], np.uint8)
    root = _prepared(tmp_path, [a, b])
    prior, frames = label_prior(root, PriorConfig(n=2, alpha=1.0))
    assert frames == ["f00", "f01"]
    # counts [[2, 1], [1, 0]] (ignore counts as non-navigable): (count + 1) / (2 + 2)
    np.testing.assert_allclose(prior, [[0.75, 0.5], [0.5, 0.25]])
    assert prior.dtype == np.float32
    prior0, _ = label_prior(root, PriorConfig(n=2, alpha=0.0))
    np.testing.assert_allclose(prior0, [[1.0, 0.5], [0.5, 0.0]])


def test_seeded_draw_matches_labelled_subset_and_common_size(tmp_path):
    from psvnet.data import labelled_subset

    labels = [np.full((4, 6), i % 2, np.uint8) for i in range(9)] + [np.ones((8, 12), np.uint8)]
    root = _prepared(tmp_path, labels)
    for seed in (0, 1, 7):
        _, frames = label_prior(root, PriorConfig(n=3, seed=seed))
        expected = [f"f{i:02d}" for i in labelled_subset(10, 0.3, seed)]
        assert frames == expected
    assert label_prior(root, PriorConfig(n=3, seed=0))[0].shape == (4, 6)  # most common size
    prior, _ = label_prior(root, PriorConfig(n=10, size=(8, 12), alpha=0.0))
    assert prior.shape == (8, 12)
    np.testing.assert_allclose(prior, 5 / 10)  # f01,f03,f05,f07 (ones) + f09 -> 5 of 10, nearest resize
    with pytest.raises(DataError, match="at least n=11 labelled frames.*found 10"):
        label_prior(root, PriorConfig(n=11))


def test_parametric_shape():
    config = PriorConfig(parametric=True, n=10, alpha=1.0)
    prior = parametric_prior((60, 200), config)
    assert prior.shape == (60, 200) and prior.dtype == np.float32
    assert 1 / 12 <= prior.min() and prior.max() <= 11 / 12  # smoothed like a label prior
    assert prior[-1, 100] > 0.9 and prior[5, 100] < 0.1  # bottom middle navigable, top not
    assert prior[-1, 0] < 0.3 and prior[-1, 60] > 0.8  # the corners fall off; wide at the bottom
    assert prior[35, 60] < prior[-1, 60]  # narrower towards the horizon
    np.testing.assert_allclose(prior, prior[:, ::-1], atol=1e-6)  # left-right symmetric


def test_make_prior_outputs_and_cli(tmp_path):
    labels = [np.array([[1, 0, 0], [1, 1, 0]], np.uint8)] * 3
    root = _prepared(tmp_path / "p", labels)
    result = make_prior(root, PriorConfig(n=3), dataset="kitti")
    assert result.out == root / "prior.npy"
    np.testing.assert_array_equal(np.load(root / "prior.npy"), result.prior)
    assert read_png(root / "prior.png", mode="gray").tolist() == [[204, 51, 51], [204, 204, 51]]
    meta = json.loads((root / "prior.json").read_text())
    assert meta["frames"] == ["f00", "f01", "f02"] and meta["config"]["n"] == 3 and meta["mode"] == "labels"
    runner = CliRunner()
    params = tmp_path / "params.yaml"
    params.write_text("prior:\n  kitti:\n    alpha: 0.5\n")
    out = tmp_path / "x" / "p.npy"
    res = runner.invoke(main, ["prior", "--dataset", "kitti", "--prepared", str(root), "--n", "2", "--seed", "0",
                               "--out", str(out), "--params", str(params)])
    assert res.exit_code == 0, res.output
    assert "prior kitti: 2x3 from 2 labelled train frames" in res.output
    np.testing.assert_allclose(np.load(out), [[5 / 6, 1 / 6, 1 / 6], [5 / 6, 5 / 6, 1 / 6]], rtol=1e-6)
    assert json.loads(out.with_suffix(".json").read_text())["config"]["alpha"] == 0.5
    res = runner.invoke(main, ["prior", "--dataset", "indoor", "--prepared", str(root), "--parametric",
                               "--size", "30", "40", "--out", str(tmp_path / "i.npy"), "--params", str(params)])
    assert res.exit_code == 0, res.output
    assert np.load(tmp_path / "i.npy").shape == (30, 40)
    res = runner.invoke(main, ["prior", "--dataset", "kitti", "--prepared", str(root), "--n", "9",
                               "--params", str(params)])
    assert res.exit_code == 2 and "at least n=9" in res.output


def test_section_reads_another_parametric_shape(tmp_path):
    """``--section S`` reads ``prior.S`` (the outdoor route world's shape for its INDOOR-layout frames); without
    it the dataset's section applies, and the two priors differ as their shapes do."""
    root = _prepared(tmp_path / "p", [np.ones((2, 3), np.uint8)])
    params = tmp_path / "params.yaml"
    params.write_text("prior:\n  indoor: {parametric: true, horizon: 0.45, top_width: 0.15, bottom_width: 0.5}\n"
                      "  wide: {parametric: true, n: 3, horizon: 0.2, top_width: 0.4, bottom_width: 0.5}\n")
    runner = CliRunner()
    outs = {}
    for section in (None, "wide"):
        out = tmp_path / f"{section}.npy"
        args = ["prior", "--dataset", "indoor", "--prepared", str(root), "--size", "40", "60", "--out", str(out),
                "--params", str(params)] + (["--section", section] if section else [])
        res = runner.invoke(main, args)
        assert res.exit_code == 0, res.output
        outs[section] = np.load(out)
    expected = parametric_prior((40, 60), PriorConfig(parametric=True, n=3, horizon=0.2, top_width=0.4,
                                                      bottom_width=0.5))
    np.testing.assert_allclose(outs["wide"], expected, rtol=1e-6)
    assert outs["wide"].max() == pytest.approx(4 / 5, rel=1e-4)  # n 3: (3 + 1) / (3 + 2)
    assert outs[None][10, 30] < 0.2 < outs["wide"][10, 30]  # above the indoor horizon, below the wide one's
    res = runner.invoke(main, ["prior", "--dataset", "indoor", "--prepared", str(root), "--section", "wdie",
                               "--params", str(params)])
    assert res.exit_code == 2 and "prior.wdie" in res.output and "indoor, wide" in res.output  # a typo, named
