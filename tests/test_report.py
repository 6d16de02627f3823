"""``psvnet report`` over a matrix of real evaluations of a fake method (tiny frames), with the prior
alone, training records and curves, and collapsed / unconverged / old-style evaluations."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from click.testing import CliRunner
from test_evaluate_fixture import FakeMethod, write_checkpoint, write_prepared

from psvdata.errors import DataError
from psvnet import methods
from psvnet.checkpoint import save_checkpoint
from psvnet.cli import main
from psvnet.evaluate import EvaluateConfig, evaluate, side_paths
from psvnet.report import ReportConfig, expected_runs, figures, report
from psvnet.report.readme import seeds_section

FRACTIONS = (0.0, 0.01, 0.3, 1.0)
# columns (of 12) each method misses, by label fraction: PSV best and little hurt by the domain shift
DROP = {"sne": (0.75, 0.5, 1 / 3, 1 / 6), "off": (0.75, 5 / 12, 0.25, 1 / 12), "psv": (1 / 6, 1 / 12, 1 / 12, 0.0)}
DOMAIN_EXTRA = {"sne": 2 / 12, "off": 2 / 12, "psv": 1 / 12}
# the prior is navigable on rows 3..7 of 8: IoU 4/5 and 3/5 on the two test frames (ground from row 4 / 5)
PRIOR = np.tile(np.linspace(0.2, 1.0, 8, dtype=np.float32)[:, None], (1, 12))
PRIOR_MIOU = 0.7
THREE = ("sne", "off", "psv")  # the fixture's methods (the default adds "PSV-Net, ours", psvx)


class ReportFake(FakeMethod):
    """FakeMethod with PSV-Net's ``prior`` head: the checkpoint's prior as the probability."""

    heads = (*FakeMethod.heads, "prior")
    default_head = "net2"  # as PSV-Net, whose name it is registered under

    def __init__(self, config, input_size, prior=None) -> None:
        super().__init__(config, input_size, prior)
        self.prior = None if prior is None else torch.as_tensor(prior)

    def predict(self, batch, head=None):
        if head == "prior":
            return {"prob": self.prior.expand(batch["normals"].shape[0], *self.prior.shape)}
        return super().predict(batch, head)


def training_record(method: str, fraction: float, **changes) -> tuple[dict, list[dict]]:
    """A training record (keys of psvnet.train_monitor.training_summary) and its history rows; the baselines at
    0% labels are untrained (no step, no history)."""
    if method != "psv" and fraction == 0.0:
        return {"budget": "300 steps", "steps": 0, "epochs": 0, "batch_size": 4, "frames": 0, "labelled_frames": 0,
                "val_frames": 1, "wall_s": 0.0, "final_train_loss": None, "best_val_iou": None,
                "selected_epoch": None, "selected_step": None, "select": "best_val",
                "initialisation": "from scratch", "converged": None, "convergence": "no validation curve"}, []
    history = [{"epoch": e, "step": 100 * e, "loss": 1.0 / e, "lr0": 1e-3, "seconds": 2.5,
                "train_iou": 0.5 + 0.1 * e, "val_iou": None if e == 2 else 0.4 + 0.1 * e} for e in (1, 2, 3)]
    record = {"budget": "300 steps", "steps": 300, "epochs": 3, "batch_size": 4, "frames": 10,
              "labelled_frames": max(1, round(10 * fraction)) if fraction else 0, "val_frames": 1, "wall_s": 7.5,
              "final_train_loss": 1 / 3, "best_val_iou": 0.7, "selected_epoch": 3, "selected_step": 300,
              "select": "best_val" if method != "psv" else "last",
              "initialisation": "ImageNet-initialised from resnet18.pth" if method == "sne" else "from scratch",
              "converged": True, "convergence": "validation IoU rose +0.000 over the last quarter of the run"}
    return {**record, **changes}, history


def with_training(path: Path, method: str, fraction: float, **changes) -> Path:
    """Store a training record and history in a FakeMethod checkpoint (as psvnet train does)."""
    ckpt = torch.load(path, weights_only=False)
    ckpt["training"], ckpt["history"] = training_record(method, fraction, **changes)
    save_checkpoint(path, ckpt)
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A runs tree with every evaluation the report expects, built once for the module's tests."""
    mp = pytest.MonkeyPatch()
    for name in ("sne", "off", "psv"):
        mp.setitem(methods.METHODS, name, f"{__name__}:ReportFake")
    root = tmp_path_factory.mktemp("report")
    prepared = write_prepared(root / "prep", n_test=2, size=(8, 12))
    indoor = write_prepared(root / "indoor", n_test=2, size=(8, 12), labelled=False, split="train")
    examples = EvaluateConfig(examples=2, data_source="synthetic")
    for dataset in ("kitti", "cityscapes"):
        for method, drops in DROP.items():
            for fraction, drop in zip(FRACTIONS, drops, strict=True):
                run = root / "runs" / dataset / method / f"labels_{round(100 * fraction)}"
                ckpt = with_training(write_checkpoint(run / "model.pt", dataset=dataset, label_fraction=fraction,
                                                      drop=drop, method=method, prior=PRIOR), method, fraction)
                evaluate(ckpt, prepared, dataset, run / "metrics.json", examples)
                if dataset == "kitti":
                    cross = with_training(write_checkpoint(run / "cross.pt", dataset=dataset, label_fraction=fraction,
                                                           drop=min(1.0, drop + DOMAIN_EXTRA[method]),
                                                           method=method), method, fraction)
                    evaluate(cross, prepared, "orfd", run / "metrics_orfd.json", EvaluateConfig(fit="bottom_crop"))
                if method == "psv" and fraction == 0.0:
                    evaluate(ckpt, prepared, dataset, run / "metrics_net1.json", EvaluateConfig(head="net1"))
                    evaluate(ckpt, prepared, dataset, run / "metrics_prior.json", EvaluateConfig(head="prior"))
                    if dataset == "kitti":
                        evaluate(ckpt, prepared, "orfd", run / "metrics_prior_orfd.json",
                                 EvaluateConfig(head="prior", fit="bottom_crop"))
                    if dataset == "kitti":
                        evaluate(ckpt, indoor, "indoor", run / "metrics_indoor.json",
                                 EvaluateConfig(split="train", examples=2))
    yield root
    mp.undo()


def capture_figures(monkeypatch) -> dict:
    """Keep every figure the report saves, by file name (still written)."""
    figs = {}
    save = figures.save_figure

    def keep(fig, path, dpi):
        figs[Path(path).name] = fig
        save(fig, path, dpi)

    monkeypatch.setattr(figures, "save_figure", keep)
    return figs


def copy_runs(runs: Path, tmp_path: Path) -> Path:
    """A copy of the module's runs tree that a test may change."""
    return Path(shutil.copytree(runs / "runs", tmp_path / "runs"))


def test_full_report(runs, tmp_path, monkeypatch):
    speed = tmp_path / "speed.json"
    speed.write_text(json.dumps({"inference": [
        {"method": "psv", "label": "PSV-Net E2", "size": "192x624", "params_m": 1.25, "fps": 20.5},
        {"method": "psv", "label": "PSV-Net E2", "size": "384x1248", "params_m": 1.25, "fps": 6.0},
        {"method": "sne", "label": "SNE-RoadSeg-18", "size": "192x624", "params_m": 28.4, "fps": 3.0},
        {"method": "off", "label": "OFF-Net-b0", "size": "192x624", "error": "not available"}]}))
    out = tmp_path / "reports"
    psv_ckpt = runs / "runs" / "kitti" / "psv" / "labels_0" / "model.pt"
    figs = capture_figures(monkeypatch)
    summary = report([runs / "runs"], out, ReportConfig(methods=THREE), speed=speed, dataflow_checkpoint=psv_ckpt,
                     dataflow_prepared=runs / "prep")
    assert summary["missing"] == [] and summary["warnings"] == []
    assert summary["n_evaluations"] == 2 * 12 + 12 + 2 + 1 + 3  # + the prior alone: KITTI, Cityscapes, ORFD
    assert summary["data_source"] == "unknown"  # the cross evaluations were not told
    for name in ("label_efficiency_kitti.png", "label_efficiency_kitti.csv", "label_efficiency_cityscapes.png",
                 "domain_adaptation.md", "domain_adaptation.tex", "domain_adaptation.csv", "ablation.md",
                 "ablation.tex", "ablation.csv", "qualitative_kitti.png", "qualitative_cityscapes.png",
                 "dataflow.png", "indoor_examples.png", "speed.md", "speed.csv", "README.md", "summary.json",
                 "training_runs.md", "training_runs.csv", "training_curves.png"):
        assert (out / name).is_file(), name
    curve = pd.read_csv(out / "label_efficiency_kitti.csv")
    psv = curve[curve["method"] == "psv"].set_index("label_percent")
    assert psv.loc[0.0, "miou_mean"] == pytest.approx(1 - 1 / 6)  # drop 2 of 12 ground columns
    assert psv.loc[100.0, "miou_mean"] == 1.0
    prior = curve[curve["method"] == "prior"]
    assert prior["label_percent"].tolist() == [0.0, 1.0, 30.0, 100.0]  # one value under every fraction
    assert prior["miou_mean"].tolist() == pytest.approx([PRIOR_MIOU] * 4)
    assert not curve["collapsed"].any() and not curve["unconverged"].any()
    prior_line = [ln for ln in figs["label_efficiency_kitti.png"].axes[0].lines if ln.get_label() == "Prior alone"]
    assert len(prior_line) == 1 and prior_line[0].get_linestyle() == "--"
    assert prior_line[0].get_ydata()[0] == pytest.approx(PRIOR_MIOU)
    domain = pd.read_csv(out / "domain_adaptation.csv").set_index(["method", "label_percent"])
    assert domain.loc[("sne", 1.0), "miou_mean"] == pytest.approx(1 - 8 / 12)
    assert domain.loc[("psv", 0.0), "paper_mean"] == 0.762
    md = (out / "domain_adaptation.md").read_text()
    assert md.splitlines()[0] == "| labels | SNE-RoadSeg | OFF-Net | PSV-Net | Prior alone |"
    assert "| 1% | 0.333 ± 0.000 | 0.417 ± 0.000 | 0.833 ± 0.000 | 0.700 ± 0.100 |" in md
    assert r"$0.833 \pm 0.000$" in (out / "domain_adaptation.tex").read_text()
    ablation = pd.read_csv(out / "ablation.csv").set_index(["dataset", "row"])
    # Net-I also drops columns 2..3 (left third): recall 8/12 vs 10/12
    assert ablation.loc[("kitti", "Net-I"), "R"] == pytest.approx(100 * 8 / 12)
    assert ablation.loc[("kitti", "gain"), "IoU"] == pytest.approx(100 * 2 / 12)
    assert ablation.loc[("cityscapes", "Net-II"), "paper_IoU"] == 58.4
    assert ablation.loc[("kitti", "Prior"), "IoU"] == pytest.approx(100 * 84 / 120)  # pooled: 36 false positives
    rows = [line.split(" |")[0] for line in (out / "ablation.md").read_text().splitlines()[2:6]]
    assert rows == ["| KITTI Prior", "| KITTI Net-I", "| KITTI Net-II", "| KITTI gain"]
    speed_md = (out / "speed.md").read_text()
    assert "| PSV-Net E2 | 1.2 | 20.50 | 6.00 |" in speed_md
    assert "| SNE-RoadSeg-18 | 28.4 | 3.00 | missing |" in speed_md  # not measured at 384x1248
    assert "| OFF-Net-b0 | missing | missing | missing |" in speed_md  # an error row
    statuses = {c["claim"]: c["status"] for c in summary["claims"]}
    assert all(s == "holds" for s in statuses.values()), statuses
    assert len(statuses) == 2 * (1 + 1 + 3) + 2 + 1
    details = {c["claim"]: c["detail"] for c in summary["claims"]}
    assert details["KITTI: PSV-Net at 0% labels beats the prior alone"] == \
        "PSV-Net 0%: 0.833, prior alone: 0.700 (gain +0.133)"
    assert summary["flagged"] == []
    runs_csv = pd.read_csv(out / "training_runs.csv")
    assert list(runs_csv.columns[:15]) == ["method", "dataset", "label_percent", "labelled_frames", "steps", "epochs",
                                           "batch_size", "wall_s", "final_train_loss", "best_val_iou",
                                           "selected_epoch", "select", "initialisation", "converged", "collapsed"]
    assert len(runs_csv) == 2 * (3 * 4 - 2)  # the baselines at 0% are untrained by design
    sne = runs_csv[(runs_csv["method"] == "sne") & (runs_csv["dataset"] == "kitti")].set_index("label_percent")
    assert sne.loc[30.0, "labelled_frames"] == 3 and sne.loc[30.0, "steps"] == 300
    assert sne.loc[30.0, "initialisation"] == "ImageNet-initialised from resnet18.pth"
    assert "SNE-RoadSeg trained on KITTI with 0% labels" in (out / "training_runs.md").read_text()
    curves_fig = figs["training_curves.png"]
    psv_panel = curves_fig.axes[2]  # row KITTI, column PSV-Net
    assert [ln.get_label() for ln in psv_panel.lines] == ["0%", "1%", "30%", "100%"]
    assert list(psv_panel.lines[0].get_xdata()) == [100, 300]  # epoch 2 was not monitored
    assert list(psv_panel.lines[0].get_ydata()) == pytest.approx([0.5, 0.7])  # validation IoU
    assert "0%: untrained" in psv_panel.figure.axes[0].texts[0].get_text()  # SNE-RoadSeg panel
    readme = (out / "README.md").read_text()
    assert "| Prior alone | 0.700 ± 0.100 | 0.700 ± 0.100 | 0.700 ± 0.100 | 0.700 ± 0.100 |" in readme
    assert "does not depend on the label fraction" in readme
    assert ("- **SNE-RoadSeg**: budget 300 steps; batch size 4; checkpoint selection the weights of the best "
            "validation IoU (`best_val`); initialisation ImageNet-initialised from resnet18.pth") in readme
    assert "- **PSV-Net**: budget 300 steps; batch size 4; checkpoint selection the last weights" in readme
    assert "None: no evaluation is collapsed or unconverged." in readme
    assert "0.833 ± 0.000 / 0.781 ± 0.092" in readme  # ours / paper, PSV-Net 1% on ORFD
    assert "untrained networks" in readme and "Every expected evaluation was found." in readme
    assert "bottom_crop" in readme and "trained on KITTI and applied as is" in readme
    assert "Data flow of PSV-Net" in readme


def test_missing_runs_are_listed_and_the_rest_rendered(runs, tmp_path):
    keep = [p for p in sorted((runs / "runs").rglob("metrics*.json"))
            if not (p.parts[-3] == "off" and p.name == "metrics_orfd.json") and "cityscapes" not in p.parts]
    out = tmp_path / "reports"
    (tmp_path / "none.yaml").write_text('report: {methods: [sne, "off", psv]}\n')  # else the built-in defaults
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
        report([runs / "runs"], tmp_path / "out", ReportConfig(methods=THREE, dataflow_frame="nope"),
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
    keys = expected_runs(ReportConfig(methods=THREE))
    # net2 at the ablation fraction is the curve run; the prior alone of KITTI, Cityscapes and KITTI -> ORFD
    assert len(keys) == 2 * 3 * 4 + 3 * 4 + 2 + 3
    assert len(set(keys)) == len(keys)
    both = expected_runs(ReportConfig())  # the default: both PSV-Net rows, each with its Net-I
    assert len(both) == 2 * 4 * 4 + 4 * 4 + 2 * 2 + 3 and len(set(both)) == len(both)


def test_collapsed_and_unconverged_runs_are_marked_and_hold_no_claim(runs, tmp_path, monkeypatch):
    tree = copy_runs(runs, tmp_path)
    off1 = tree / "cityscapes" / "off" / "labels_1"  # predicts nothing: collapsed
    ckpt = with_training(write_checkpoint(off1 / "model.pt", dataset="cityscapes", label_fraction=0.01, drop=1.0,
                                          method="off"), "off", 0.01)
    evaluate(ckpt, runs / "prep", "cityscapes", off1 / "metrics.json")
    sne30 = tree / "kitti" / "sne" / "labels_30"
    rising = "validation IoU rose +0.200 over the last quarter of the run (> 0.02: still rising)"
    ckpt = with_training(sne30 / "model.pt", "sne", 0.3, converged=False, convergence=rising, budget="15 epochs")
    evaluate(ckpt, runs / "prep", "kitti", sne30 / "metrics.json")
    figs = capture_figures(monkeypatch)
    out = tmp_path / "reports"
    summary = report([tree], out, ReportConfig(methods=THREE))

    curve = pd.read_csv(out / "label_efficiency_cityscapes.csv").set_index(["method", "label_percent"])
    assert curve.loc[("off", 1.0), "collapsed"] and curve["collapsed"].sum() == 1
    assert "predicts navigable on 0.0 %" in curve.loc[("off", 1.0), "flag_reason"]
    assert pd.read_csv(out / "label_efficiency_kitti.csv").set_index(["method", "label_percent"]).loc[
        ("sne", 30.0), "unconverged"]
    readme = (out / "README.md").read_text()
    assert "| OFF-Net | 0.250 ± 0.000 | 0.000 ± 0.000 (collapsed) | 0.750 ± 0.000 | 0.917 ± 0.000 |" in readme
    assert "| SNE-RoadSeg | 0.250 ± 0.000 | 0.500 ± 0.000 | 0.667 ± 0.000 (unconverged) | 0.833 ± 0.000 |" in readme
    assert ("- OFF-Net trained on Cityscapes with 1% labels: collapsed (predicts navigable on 0.0 % of the valid "
            "pixels (almost nothing))") in readme
    assert f"- SNE-RoadSeg trained on KITTI with 30% labels: unconverged ({rising})" in readme
    assert "budget differs between runs: 300 steps (KITTI 1%, KITTI 100%, Cityscapes 1%" in readme
    assert "; 15 epochs (KITTI 30%)" in readme
    assert [f["run"] for f in summary["flagged"]] == ["OFF-Net trained on Cityscapes with 1% labels",
                                                      "SNE-RoadSeg trained on KITTI with 30% labels"]

    claims = {c["claim"]: c for c in summary["claims"]}
    blocked = {"Cityscapes: PSV-Net at 0% labels is above the baselines at 1%",
               "Cityscapes: OFF-Net improves with labels", "KITTI: SNE-RoadSeg improves with labels",
               "KITTI -> ORFD hurts the baselines more than PSV-Net (mean mIoU drop over the labelled fractions)"}
    assert {t for t, c in claims.items() if c["status"] != "holds"} == blocked
    assert all(claims[t]["status"] == "not established" for t in blocked)
    assert "OFF-Net 1% (Cityscapes) collapsed: predicts navigable on 0.0 %" in claims[
        "Cityscapes: OFF-Net improves with labels"]["detail"]
    assert f"SNE-RoadSeg 30% (KITTI) unconverged: {rising}" in claims[
        "KITTI: SNE-RoadSeg improves with labels"]["detail"]

    table = pd.read_csv(out / "training_runs.csv").set_index(["method", "dataset", "label_percent"])
    assert table.loc[("off", "cityscapes", 1.0), "collapsed"] and not table.loc[("sne", "kitti", 30.0), "collapsed"]
    assert not table.loc[("sne", "kitti", 30.0), "converged"] and table.loc[("sne", "kitti", 1.0), "converged"]
    md = (out / "training_runs.md").read_text()
    assert "| SNE-RoadSeg | KITTI | 30% | 3 | 300 | 3 | 4 | 7.5 | 0.333 | 0.700 | 3 | best_val |" in md
    assert md.count("**no**") == 1 and md.count("**yes**") == 1

    def labelled(fig, index):
        return {ln.get_label(): ln for ln in fig.axes[index].lines}

    marks = labelled(figs["label_efficiency_cityscapes.png"], 0)
    assert marks["collapsed"].get_marker() == "x" and marks["collapsed"].get_color() == "red"
    assert "unconverged" in labelled(figs["label_efficiency_kitti.png"], 0)
    assert "1% (collapsed)" in labelled(figs["training_curves.png"], 4)  # row Cityscapes, column OFF-Net
    assert "30% (unconverged)" in labelled(figs["training_curves.png"], 0)
    titles = [ax.get_title() for ax in figs["qualitative_cityscapes.png"].axes]
    assert "O-1 (collapsed)" in titles and "O-30" in titles


def test_old_style_metrics_without_the_new_keys(runs, tmp_path):
    tree = copy_runs(runs, tmp_path)
    for path in tree.rglob("metrics*.json"):
        data = json.loads(path.read_text())
        for key in ("predicted_positive_share", "collapsed", "collapse_reason", "training"):
            del data[key]
        path.write_text(json.dumps(data))
        side_paths(path)["history"].unlink()
    out = tmp_path / "reports"
    summary = report([tree], out, ReportConfig(methods=THREE))
    assert summary["n_evaluations"] == 42 and summary["flagged"] == []
    assert all(c["status"] == "holds" for c in summary["claims"]), summary["claims"]
    table = pd.read_csv(out / "training_runs.csv")
    assert len(table) == 2 * 3 * 4 and not table["training_record"].any()  # untrained or not: unknown
    assert (out / "training_curves.png").is_file()
    readme = (out / "README.md").read_text()
    assert "- **OFF-Net**: no training record (evaluations written before it existed)" in readme
    assert "| Prior alone | 0.700 ± 0.100 |" in readme


def test_the_seed_study_reaches_the_report_and_its_claims(runs, tmp_path):
    """``<runs>/seeds/<dataset>.json`` (``psvnet seeds``) becomes a report section and interval claims."""
    tree = tmp_path / "evals"
    shutil.copytree(runs / "runs", tree)
    comparison = {"comparison": "psvx Net-II - psv Net-II", "dataset": "kitti", "margin": 0.0, "mean": 0.103,
                  "low": 0.014, "high": 0.21, "seeds": 3, "images": 10, "verdict": "holds"}
    (tree / "seeds").mkdir()
    (tree / "seeds" / "kitti.json").write_text(json.dumps({"dataset": "kitti", "seeds": [0, 1, 2],
                                                            "comparisons": [comparison]}))
    (tree / "seeds" / "kitti.md").write_text("| comparison | test set | mean |\n|---|---|---|\n| the seeds table |\n")
    out = tmp_path / "reports"
    summary = report([tree], out, ReportConfig(methods=THREE))
    assert [c["comparison"] for c in summary["seed_claims"]] == ["psvx Net-II - psv Net-II"]
    assert summary["seed_claims"][0]["seeds"] == [0, 1, 2]
    readme = (out / "README.md").read_text()
    assert "- **holds**: psvx Net-II - psv Net-II on kitti: +0.103 [+0.014, +0.210], seeds 0, 1, 2" in readme
    assert "## PSV-Net at 0 % labels over training seeds" in readme and "| the seeds table |" in readme
    assert "Not measured: `psvnet seeds" in "\n".join(seeds_section({}))  # a report without the seeds stage


def test_a_flag_missing_from_a_table_row_is_no_flag() -> None:
    """A DataFrame row reads a column its record lacked as NaN: the ablation's gain row once showed
    "frame-independent" beside two heads that were not (``bool(nan)`` is True)."""
    from psvnet.report.tables import flag_names

    rows = pd.DataFrame([{"collapsed": False, "frame_independent": True}, {"collapsed": False}]).to_dict("records")
    assert flag_names(rows[0]) == ["frame-independent"] and flag_names(rows[1]) == []
    assert flag_names({"unconverged": True, "frame_independent": np.float64("nan")}) == ["unconverged"]


def test_choices_section_states_each_methods_choice_and_the_labels_it_read(tmp_path: Path) -> None:
    """The report lists every tuned choice with the labels it consumed, read from the committed tuning and
    departure tables (`psvnet tune`, `psvnet departures`)."""
    from psvnet.report.collect import committed_studies
    from psvnet.report.readme import choices_section

    (tmp_path / "tuning").mkdir()
    (tmp_path / "departures").mkdir()
    used = {"training": 14, "validation": 12, "prior": 0, "distinct": 26}
    tuning = {"dataset": "kitti", "reference_labels": 0.3, "chosen": {
        "sne": {"factor": 3.0, "rates": {"lr": 0.003}, "val_miou": 0.81},
        "psvx": {"factor": 1 / 3, "rates": {"lr1": 0.0003333}, "val_miou": 0.74}},
        "labels_consumed": {"sne": used, "psvx": {**used, "prior": 10, "distinct": 34}}}
    (tmp_path / "tuning" / "kitti.json").write_text(json.dumps(tuning))
    (tmp_path / "tuning" / "kitti.md").write_text("| method | factor |\n")
    departures = {"labels_consumed": 12, "rows": [{"per_seed": [{"transfer_frames": 6}]}]}
    (tmp_path / "departures" / "kitti.json").write_text(json.dumps(departures))
    lines = choices_section(committed_studies([tmp_path], ["kitti", "cityscapes"], "tuning"),
                            committed_studies([tmp_path], ["kitti", "cityscapes"], "departures"))
    text = "\n".join(lines)
    assert ("- sne: x3 (lr 0.003), validation mIoU 0.810; labels read by its choices: 14 labelled training "
            "frames") in text
    assert "beside the prior's 10 (34 distinct frames in all)" in text and "| method | factor |" in text
    assert "its departures" in text and "6 of the target dataset's train + val frames" in text
    assert "Cityscapes" not in text  # a dataset without a tuning table is left out
    assert "Not measured" in "\n".join(choices_section({}, {}))
