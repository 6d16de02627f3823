"""``psvnet report`` over a matrix of real evaluations of a fake method (tiny frames)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from test_evaluate_fixture import register_fake, write_checkpoint, write_prepared

from psvdata.errors import DataError
from psvnet.cli import main
from psvnet.evaluate import EvaluateConfig, evaluate
from psvnet.report import ReportConfig, expected_runs, report

FRACTIONS = (0.0, 0.01, 0.3, 1.0)
# columns (of 12) each method misses, by label fraction: PSV best and little hurt by the domain shift
DROP = {"sne": (0.75, 0.5, 1 / 3, 1 / 6), "off": (0.75, 5 / 12, 0.25, 1 / 12), "psv": (1 / 6, 1 / 12, 1 / 12, 0.0)}
DOMAIN_EXTRA = {"sne": 2 / 12, "off": 2 / 12, "psv": 1 / 12}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A runs tree with every evaluation the report expects, built once for the module's tests."""
    mp = pytest.MonkeyPatch()
    register_fake(mp, ("sne", "off", "psv"))
    root = tmp_path_factory.mktemp("report")
    prepared = write_prepared(root / "prep", n_test=2, size=(8, 12))
    indoor = write_prepared(root / "indoor", n_test=2, size=(8, 12), labelled=False, split="train")
    prior = np.tile(np.linspace(0.1, 0.9, 8, dtype=np.float32)[:, None], (1, 12))
    examples = EvaluateConfig(examples=2, data_source="synthetic")
    for dataset in ("kitti", "cityscapes"):
        for method, drops in DROP.items():
            for fraction, drop in zip(FRACTIONS, drops, strict=True):
                run = root / "runs" / dataset / method / f"labels_{round(100 * fraction)}"
                ckpt = write_checkpoint(run / "model.pt", dataset=dataset, label_fraction=fraction, drop=drop,
                                        method=method, prior=prior)
                evaluate(ckpt, prepared, dataset, run / "metrics.json", examples)
                if dataset == "kitti":
                    cross = write_checkpoint(run / "cross.pt", dataset=dataset, label_fraction=fraction,
                                             drop=min(1.0, drop + DOMAIN_EXTRA[method]), method=method)
                    evaluate(cross, prepared, "orfd", run / "metrics_orfd.json", EvaluateConfig(fit="bottom_crop"))
                if method == "psv" and fraction == 0.0:
                    evaluate(ckpt, prepared, dataset, run / "metrics_net1.json", EvaluateConfig(head="net1"))
                    if dataset == "kitti":
                        evaluate(ckpt, indoor, "indoor", run / "metrics_indoor.json",
                                 EvaluateConfig(split="train", examples=2))
    yield root
    mp.undo()


def test_full_report(runs, tmp_path):
    speed = tmp_path / "speed.json"
    speed.write_text(json.dumps({"inference": [
        {"method": "psv", "label": "PSV-Net E2", "size": "192x624", "params_m": 1.25, "fps": 20.5},
        {"method": "psv", "label": "PSV-Net E2", "size": "384x1248", "params_m": 1.25, "fps": 6.0},
        {"method": "sne", "label": "SNE-RoadSeg-18", "size": "192x624", "params_m": 28.4, "fps": 3.0},
        {"method": "off", "label": "OFF-Net-b0", "size": "192x624", "error": "not available"}]}))
    out = tmp_path / "reports"
    psv_ckpt = runs / "runs" / "kitti" / "psv" / "labels_0" / "model.pt"
    summary = report([runs / "runs"], out, ReportConfig(), speed=speed, dataflow_checkpoint=psv_ckpt,
                     dataflow_prepared=runs / "prep")
    assert summary["missing"] == [] and summary["warnings"] == []
    assert summary["n_evaluations"] == 2 * 12 + 12 + 2 + 1
    assert summary["data_source"] == "unknown"  # the cross evaluations were not told
    for name in ("label_efficiency_kitti.png", "label_efficiency_kitti.csv", "label_efficiency_cityscapes.png",
                 "domain_adaptation.md", "domain_adaptation.tex", "domain_adaptation.csv", "ablation.md",
                 "ablation.tex", "ablation.csv", "qualitative_kitti.png", "qualitative_cityscapes.png",
                 "dataflow.png", "indoor_examples.png", "speed.md", "speed.csv", "README.md", "summary.json"):
        assert (out / name).is_file(), name
    curve = pd.read_csv(out / "label_efficiency_kitti.csv")
    psv = curve[curve["method"] == "psv"].set_index("label_percent")
    assert psv.loc[0.0, "miou_mean"] == pytest.approx(1 - 1 / 6)  # drop 2 of 12 ground columns
    assert psv.loc[100.0, "miou_mean"] == 1.0
    domain = pd.read_csv(out / "domain_adaptation.csv").set_index(["method", "label_percent"])
    assert domain.loc[("sne", 1.0), "miou_mean"] == pytest.approx(1 - 8 / 12)
    assert domain.loc[("psv", 0.0), "paper_mean"] == 0.762
    md = (out / "domain_adaptation.md").read_text()
    assert md.splitlines()[0] == "| labels | SNE-RoadSeg | OFF-Net | PSV-Net |"
    assert "| 1% | 0.333 ± 0.000 | 0.417 ± 0.000 | 0.833 ± 0.000 |" in md
    assert r"$0.833 \pm 0.000$" in (out / "domain_adaptation.tex").read_text()
    ablation = pd.read_csv(out / "ablation.csv").set_index(["dataset", "row"])
    # Net-I also drops columns 2..3 (left third): recall 8/12 vs 10/12
    assert ablation.loc[("kitti", "Net-I"), "R"] == pytest.approx(100 * 8 / 12)
    assert ablation.loc[("kitti", "gain"), "IoU"] == pytest.approx(100 * 2 / 12)
    assert ablation.loc[("cityscapes", "Net-II"), "paper_IoU"] == 58.4
    speed_md = (out / "speed.md").read_text()
    assert "| PSV-Net E2 | 1.2 | 20.50 | 6.00 |" in speed_md
    assert "| SNE-RoadSeg-18 | 28.4 | 3.00 | missing |" in speed_md  # not measured at 384x1248
    assert "| OFF-Net-b0 | missing | missing | missing |" in speed_md  # an error row
    statuses = {c["claim"]: c["status"] for c in summary["claims"]}
    assert all(s == "holds" for s in statuses.values()), statuses
    assert len(statuses) == 2 * (1 + 3) + 2 + 1
    readme = (out / "README.md").read_text()
    assert "0.833 ± 0.000 / 0.781 ± 0.092" in readme  # ours / paper, PSV-Net 1% on ORFD
    assert "untrained networks" in readme and "Every expected evaluation was found." in readme
    assert "bottom_crop" in readme and "trained on KITTI and applied as is" in readme
    assert "Data flow of PSV-Net" in readme


def test_missing_runs_are_listed_and_the_rest_rendered(runs, tmp_path):
    keep = [p for p in sorted((runs / "runs").rglob("metrics*.json"))
            if not (p.parts[-3] == "off" and p.name == "metrics_orfd.json") and "cityscapes" not in p.parts]
    out = tmp_path / "reports"
    (tmp_path / "none.yaml").write_text("")  # an empty parameters file: the built-in defaults
    res = CliRunner().invoke(main, ["report", *sum((["--runs", str(p)] for p in keep), []), "--out", str(out),
                                    "--data-source", "synthetic", "--params", str(tmp_path / "none.yaml")])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    missing = summary["missing"]
    assert "OFF-Net trained on KITTI with 30% labels, tested on ORFD" in missing
    assert "PSV-Net trained on Cityscapes with 0% labels (head net1)" in missing
    assert any("data-flow" in m for m in missing)
    assert len([m for m in missing if "ORFD" in m]) == 4
    assert summary["data_source"] == "synthetic"
    assert "missing: OFF-Net trained on KITTI with 1% labels, tested on ORFD" in res.output
    readme = (out / "README.md").read_text()
    assert "**synthetic demo data**" in readme
    assert "- OFF-Net trained on KITTI with 100% labels, tested on ORFD" in readme
    md = (out / "domain_adaptation.md").read_text()
    assert md.count("missing") == 4
    assert "not measurable" in {c["status"] for c in summary["claims"]}
    for name in summary["files"]:
        assert (out / name).is_file(), name
    assert pd.read_csv(out / "label_efficiency_cityscapes.csv")["present"].sum() == 0


def test_report_bad_inputs(runs, tmp_path):
    with pytest.raises(DataError, match="no such path"):
        report([tmp_path / "nowhere"], tmp_path / "out")
    other = tmp_path / "other.json"
    other.write_text('{"a": 1}')
    with pytest.raises(DataError, match="schema"):
        report([other], tmp_path / "out")
    with pytest.raises(DataError, match="frame 'nope'"):
        report([runs / "runs"], tmp_path / "out", ReportConfig(dataflow_frame="nope"),
               dataflow_checkpoint=runs / "runs" / "kitti" / "psv" / "labels_0" / "model.pt",
               dataflow_prepared=runs / "prep")
    with pytest.raises(ValueError, match="both"):
        report([runs / "runs"], tmp_path / "out", dataflow_prepared=runs / "prep")
    params = tmp_path / "params.yaml"
    params.write_text("report:\n  method: [psv]\n")
    res = CliRunner().invoke(main, ["report", "--runs", str(runs / "runs"), "--out", str(tmp_path / "o"),
                                    "--params", str(params)])
    assert res.exit_code == 2 and "method" in res.output and "Traceback" not in res.output


def test_expected_runs_cover_the_matrix():
    keys = expected_runs(ReportConfig())
    assert len(keys) == 2 * 3 * 4 + 3 * 4 + 2  # net2 at the ablation fraction is the curve run
    assert len(set(keys)) == len(keys)
