"""``psvnet tune``: every method's published rates x {1/3, 1, 3} at one reference fraction, scored on validation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from prepared_fixture import write_tiny_psv_params

from psvnet.cli import main
from psvnet.tune import FACTORS, REFERENCE_LABELS, choose, rates


def test_rates_scale_every_published_rate_and_ties_go_to_the_published_one() -> None:
    assert rates("psv", 3.0) == {"lr1": 3e-3, "decoder_lr": 3e-2, "lr2": 3e-4}
    assert rates("sne", 1 / 3) == {"lr": 3.333e-4} and rates("off", 1.0) == {"lr": 1e-3}
    tries = [{"factor": f, "val_miou": v} for f, v in ((1 / 3, 0.5), (1.0, 0.7), (3.0, 0.7))]
    assert choose(tries)["factor"] == 1.0
    assert choose([{"factor": 1 / 3, "val_miou": 0.8}, *tries[1:]])["factor"] == 1 / 3


def test_tune_trains_each_factor_and_scores_on_validation_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    params = write_tiny_psv_params(tmp_path, extra_train="  sne: {depth: 18}\n")
    (tmp_path / "prior.json").write_text(json.dumps({"frames": ["a", "b", "c"]}))  # as `psvdata prior` writes it
    import psvdata.layout
    import psvnet.data

    opened: list[str] = []  # every split any loader opens: the test split must never be one of them
    real = psvdata.layout.prepared_frames
    monkeypatch.setattr(psvnet.data, "prepared_frames", lambda root, split: opened.append(split) or real(root, split))
    out = tmp_path / "tuning" / "kitti.json"
    result = CliRunner().invoke(main, ["tune", "--dataset", "kitti", "--methods", "psv,sne", "--out", str(out),
                                       "--runs", str(tmp_path / "runs"), "--params", str(params)])
    assert result.exit_code == 0, result.output
    assert opened and set(opened) == {"train"}
    table = json.loads(out.read_text())
    assert [(t["method"], t["factor"]) for t in table["tries"]] == [(m, f) for m in ("psv", "sne") for f in FACTORS]
    for t in table["tries"]:
        run = tmp_path / "runs" / "kitti" / t["method"] / f"x{t['factor']:.3g}"
        config = json.loads((run / "config.json").read_text())
        assert config["labels"] == REFERENCE_LABELS and config["method"] == t["method"]
        assert {k: config["method_params"][k] for k in t["rates"]} == t["rates"] == rates(t["method"], t["factor"])
        scored = json.loads((run / "eval_val.json").read_text())
        assert scored["config"]["frames"] == config["val_frames"] == table["val_frames"]
        assert scored["n_images"] == len(config["val_frames"]) == 2 and t["val_miou"] == pytest.approx(
            scored["per_image"]["iou"]["mean"])
    for method, chosen in table["chosen"].items():
        assert chosen["val_miou"] == max(t["val_miou"] for t in table["tries"] if t["method"] == method)
    assert table["labels_consumed"]["sne"] == {"training": 1, "validation": 2, "prior": 0, "distinct": 3}
    assert table["labels_consumed"]["psv"] == {"training": 1, "validation": 2, "prior": 3, "distinct": 6}
    assert "| psv | 3 | lr1 0.003, decoder_lr 0.03, lr2 0.0003 |" in out.with_suffix(".md").read_text()


def test_tune_refuses_a_method_without_a_published_rate(tmp_path: Path) -> None:
    params = write_tiny_psv_params(tmp_path)
    result = CliRunner().invoke(main, ["tune", "--dataset", "kitti", "--methods", "nope", "--out",
                                       str(tmp_path / "t.json"), "--params", str(params)])
    assert result.exit_code == 2 and "no published learning rate for method 'nope'" in result.output


ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("dataset", ["kitti", "cityscapes"])
def test_the_profile_trains_with_the_committed_choice(dataset: str) -> None:
    """params.yaml resolves every tuned method's rates on ``dataset`` to ``evals/tuning/<dataset>.json``'s choice,
    and the choice is the best validation try of the committed table."""
    from psvnet.train_config import load_train_config

    table = json.loads((ROOT / "evals" / "tuning" / f"{dataset}.json").read_text())
    assert table["split"] == "validation" and table["reference_labels"] == REFERENCE_LABELS
    for method, chosen in table["chosen"].items():
        tries = [t for t in table["tries"] if t["method"] == method]
        assert [t["factor"] for t in tries] == list(FACTORS) and chosen["factor"] == choose(tries)["factor"]
        config = load_train_config(ROOT / "params.yaml", {"dataset": dataset, "method": method})
        assert {k: config.params.get(k) for k in chosen["rates"]} == chosen["rates"] == rates(method, chosen["factor"])
