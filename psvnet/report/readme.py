"""``reports/README.md``: our numbers beside the paper's, which data produced them, what is missing."""

from __future__ import annotations

from typing import Any

import pandas as pd

from psvnet.report.collect import (
    DATASET_NAMES,
    FRAME_INDEPENDENT_IOU,
    METHOD_NAMES,
    PRIOR,
    PSV_METHODS,
    ROW_NAMES,
    percent,
    percent_text,
)
from psvnet.report.paper import DOMAIN_ADAPTATION, PSV_FPS
from psvnet.report.tables import ABLATION_COLUMNS, flag_names, markdown_table, marked, mean_std_text, missing_as_none

DATA_SOURCE_TEXT = {
    "synthetic": "the **synthetic demo data** (`psvdata synth`, demo profile: tiny images, few epochs). These "
                 "numbers show that the pipeline runs end to end and how the methods behave relative to each "
                 "other on procedurally generated scenes; they are not a reproduction of the paper's numbers, "
                 "which need the real datasets and the paper profile.",
    "real": "the **real datasets** (KITTI road, Cityscapes, ORFD, INDOOR) converted with `psvdata convert`.",
    "unknown": "**unknown data**: the evaluations were not told whether their data were synthetic or real "
               "(`psvnet evaluate --data-source`, or `report.data_source` in params.yaml).",
}


PRIOR_TEXT = ("**Prior alone** is the trivial reference: the Net-I prior thresholded at 0.5 (`psvnet evaluate "
              "--head prior` of the PSV-Net 0% checkpoint). The prior does not depend on the label fraction, so "
              "its one value is repeated under every fraction.")
SELECT_TEXT = {"best_val": "the weights of the best validation IoU (`best_val`)", "last": "the last weights (`last`)"}
TRAINING_FIELDS = (("budget", "budget"), ("batch_size", "batch size"), ("select", "checkpoint selection"),
                   ("initialisation", "initialisation"))


def _name(dataset: str) -> str:
    return DATASET_NAMES.get(dataset, dataset)


def _efficiency_section(dataset: str, frame: pd.DataFrame, config: Any) -> list[str]:
    header = ["method", *[f"{percent_text(percent(f))}%" for f in config.fractions]]
    rows = []
    for method in (*config.methods, PRIOR):
        cells = frame[frame["method"] == method].set_index("label_percent")
        rows.append([ROW_NAMES.get(method, method), *[
            marked(mean_std_text(_value(cells, percent(f), "miou_mean"), _value(cells, percent(f), "miou_std")),
                   flag_names(cells.loc[percent(f)]) if percent(f) in cells.index else [])
            for f in config.fractions]])
    return [f"### {_name(dataset)}", "", markdown_table(header, rows),
            f"![label efficiency {dataset}](label_efficiency_{dataset}.png) (data: `label_efficiency_{dataset}.csv`)",
            "", *_frame_dependence(frame, config)]


def _frame_dependence(frame: pd.DataFrame, config: Any) -> list[str]:
    """Pairwise IoU of each PSV-Net row's masks across the test frames beside the GT's (frame dependence)."""
    methods = [m for m in config.methods if m in PSV_METHODS]
    gt = frame["pairwise_iou_gt"].dropna() if "pairwise_iou_gt" in frame else pd.Series(dtype=float)
    if not methods or gt.empty:
        return []
    header = ["pairwise IoU across test frames", *[f"{percent_text(percent(f))}%" for f in config.fractions]]
    rows = []
    for method in methods:
        cells = frame[frame["method"] == method].set_index("label_percent")
        rows.append([ROW_NAMES.get(method, method), *[
            "missing" if (v := _value(cells, percent(f), "pairwise_iou")) is None else f"{v:.3f}"
            for f in config.fractions]])
    return [markdown_table(header, rows),
            f"Frame dependence: the mean IoU between a row's masks of every two test frames (1 = the same mask for "
            f"every frame); the GT masks' is {float(gt.iloc[0]):.3f}. A cell at or above {FRAME_INDEPENDENT_IOU} "
            "(with the GT below it) is marked frame-independent in every table: it scores a shape, not a perception.",
            ""]


def _value(cells: pd.DataFrame, pct: float, column: str) -> float | None:
    if pct not in cells.index:
        return None
    value = cells.loc[pct, column]
    return None if pd.isna(value) else float(value)


def _differs(values: list[tuple[Any, str]]) -> str:
    """One value, or ``differs between runs: a (run, run); b (run)``."""
    groups: dict[str, list[str]] = {}
    for value, run in values:
        groups.setdefault(str(value), []).append(run)
    if len(groups) == 1:
        return next(iter(groups))
    return "differs between runs: " + "; ".join(f"{v} ({', '.join(runs)})" for v, runs in groups.items())


def _training_section(summary: dict[str, Any], training: pd.DataFrame, config: Any) -> list[str]:
    lines = ["## Training budget and initialisation", "",
             "Read from the training record of each trained run of the label-efficiency datasets. Per run: "
             "`training_runs.md` / `training_runs.csv` (labelled frames, steps, epochs, batch, wall time, final "
             "train loss, best validation IoU, selected epoch, initialisation, converged, collapsed); curves: "
             "`training_curves.png` (validation IoU on the held-out part of the training split and train loss "
             "against the optimiser step).", ""]
    records = training.to_dict("records")
    for method in config.methods:
        runs = [r for r in records if r["method"] == method]
        known = [r for r in runs if r["training_record"]]
        name = METHOD_NAMES.get(method, method)
        if not known:
            lines.append(f"- **{name}**: " + ("no trained run found" if not runs else
                                             "no training record (evaluations written before it existed)"))
            continue
        tags = [f"{_name(r['dataset'])} {percent_text(r['label_percent'])}%" for r in known]
        parts = []
        for column, text in TRAINING_FIELDS:
            values = [SELECT_TEXT.get(r[column], r[column]) if column == "select" else r[column] for r in known]
            parts.append(f"{text} {_differs(list(zip(values, tags, strict=True)))}")
        line = f"- **{name}**: " + "; ".join(parts)
        if len(known) < len(runs):
            line += (f"; {len(runs) - len(known)} run(s) without a training record (evaluated before it existed): "
                     + ", ".join(f"{_name(r['dataset'])} {percent_text(r['label_percent'])}%" for r in runs
                                 if not r["training_record"]))
        lines.append(line)
    if summary.get("untrained"):
        lines += ["", "Untrained by design (nothing to train at that label fraction): "
                  + "; ".join(summary["untrained"]) + "."]
    lines += ["", "### Collapsed or unconverged evaluations", ""]
    if summary["flagged"]:
        lines += ["Collapsed: near-constant test predictions (predicted-positive share of the valid pixels outside "
                  "2-98 %, or recall / specificity near 0); unconverged: the validation IoU's fitted rise over the "
                  "last half of training above 0.02 by more than its standard error (still climbing). They are "
                  "marked in every table and figure and no claim resting on one counts as holding.", ""]
        lines += [f"- {f['run']}: " + "; ".join(f"{k} ({v})" for k, v in f["flags"].items())
                  + (" (untrained by design: not counted against the claims)" if f["untrained"] else "")
                  for f in summary["flagged"]]
    else:
        lines.append("None: no evaluation is collapsed or unconverged.")
    return [*lines, ""]


def seeds_section(studies: dict[str, dict[str, Any]]) -> list[str]:
    """The ``psvnet seeds`` tables of each dataset (``evals/seeds/<dataset>.md``), or how to make them."""
    lines = ["## PSV-Net at 0 % labels over training seeds (paired bootstrap intervals)", ""]
    if not studies:
        return lines + ["Not measured: `psvnet seeds --dataset D --out evals/seeds/D.json` (the `seeds` stage) "
                        "retrains both PSV-Net rows under several seeds.", ""]
    lines += ["The one-seed cells above move by up to a tenth from seed to seed; these tables retrain both "
              "PSV-Net rows at 0 % labels under several training seeds (seed 0 = the run above) and judge each "
              "comparison by a paired bootstrap over test images x seeds.", ""]
    for dataset, study in studies.items():
        lines += [f"### {_name(dataset)} (`{study['_path']}`)", "", study["markdown"].rstrip(), ""]
    return lines


def choices_section(tuning: dict[str, dict[str, Any]], departures: dict[str, dict[str, Any]]) -> list[str]:
    """Every choice made on labelled frames (``psvnet tune``'s learning rates, ``psvnet departures``' settings), the
    labels each method's choices read, and the tuning tables."""
    lines = ["## Choices made on validation, and the labels they consumed", "",
             "No choice reads the test split: learning rates (`psvnet tune`, one protocol for every method: its "
             "published rates x {1/3, 1, 3} at one reference label fraction) and PSV-Net's departures "
             "(`psvnet departures`) are scored on the validation frames every run holds out.", ""]
    if not tuning:
        return lines + ["Not measured: `psvnet tune --dataset D --out evals/tuning/D.json`.", ""]
    for dataset, study in tuning.items():
        lines += [f"### {_name(dataset)} (`{study['_path']}`)", ""]
        for method, chosen in study["chosen"].items():
            used = study["labels_consumed"][method]
            rate = ", ".join(f"{k} {v:g}" for k, v in chosen["rates"].items())
            text = (f"- {method}: x{chosen['factor']:.3g} ({rate}), validation mIoU {chosen['val_miou']:.3f}; labels "
                    f"read by its choices: {used['training']} labelled training frames of the "
                    f"{study['reference_labels']:.0%} reference runs and the {used['validation']} validation frames")
            if used["prior"]:
                text += f", beside the prior's {used['prior']} ({used['distinct']} distinct frames in all)"
            extra = departures.get(dataset) if method == "psvx" else None
            if extra:
                transfer = next((s.get("transfer_frames") for r in extra["rows"] for s in r["per_seed"]
                                 if s.get("transfer_frames")), None)
                text += (f"; its departures (`{extra['_path']}`) the same {extra['labels_consumed']} validation "
                         "frames" + (f" and {transfer} of the target dataset's train + val frames" if transfer else ""))
            lines.append(text)
        lines += ["", study["markdown"].rstrip(), ""]
    return lines


def readme(summary: dict[str, Any], curves: dict[str, pd.DataFrame], domain: dict[str, Any],
           ablation: dict[str, Any], speed: dict[str, Any], training: pd.DataFrame, config: Any,
           routes: list[str] | None = None, studies: dict[str, dict[str, Any]] | None = None,
           choices: list[str] | None = None) -> str:
    """The Markdown text of ``reports/README.md`` (``training``: the frame of the per-run training table;
    ``routes``: the lines of :func:`psvnet.report.routes.route_section`; ``studies``: the ``psvnet seeds``
    results by dataset, :func:`psvnet.report.collect.committed_studies`; ``choices``: the lines of
    :func:`choices_section`)."""
    lines = ["# Results: PSV-Net and its baselines", "",
             f"These numbers were produced from {DATA_SOURCE_TEXT[summary['data_source']]}", "",
             f"{summary['n_evaluations']} evaluations were found. mIoU is the mean ± standard deviation over test "
             "images of the per-image IoU of the navigable class (the paper's headline metric), counted over "
             "the valid pixels at each label's original resolution.", ""]
    lines += ["## Missing", ""]
    if summary["missing"]:
        lines += ["The report renders what exists; these expected inputs were not found:", ""]
        lines += [f"- {m}" for m in summary["missing"]] + [""]
    else:
        lines += ["Every expected evaluation was found.", ""]
    if summary["warnings"]:
        lines += ["Warnings:", ""] + [f"- {w}" for w in summary["warnings"]] + [""]

    lines += ["## Label efficiency (mIoU against % training labels)", "",
              "The paper shows these curves as figures only (no numbers to put beside ours). SNE-RoadSeg and "
              "OFF-Net train on the labelled subset only, so at 0% labels they are **untrained networks** "
              "(seeded random weights), drawn with hollow markers; PSV-Net at 0% is fully self-supervised. "
              f"{PRIOR_TEXT} In the figures it is the dashed line; a red x marks a collapsed evaluation and an "
              "orange square an unconverged one.", ""]
    for dataset, frame in curves.items():
        lines += _efficiency_section(dataset, frame, config)

    train, test = config.domain_train, config.domain_test
    lines += [f"## Domain adaptation {_name(train)} -> {_name(test)} (mIoU, ours / paper)", ""]
    frame = domain["frame"].set_index(["label_percent", "method"])
    header = ["labels", *[ROW_NAMES.get(m, m) for m in (*config.methods, PRIOR)]]
    rows = []
    for fraction in config.fractions:
        pct = percent(fraction)
        row = [f"{percent_text(pct)}%"]
        for method in (*config.methods, PRIOR):
            ours = frame.loc[(pct, method)]
            paper = DOMAIN_ADAPTATION.get(method, {}).get(pct)
            cell = mean_std_text(missing_as_none(ours["miou_mean"]), missing_as_none(ours["miou_std"]))
            row.append(f"{marked(cell, flag_names(ours))} / {'n/a' if paper is None else mean_std_text(*paper)}")
        rows.append(row)
    fits = ", ".join(summary.get("domain_fits") or ["no evaluation"])
    lines += [markdown_table(header, rows),
              f"Models trained on {_name(train)} are tested on {_name(test)} without retraining; frames were "
              f"brought to the {_name(train)} input size with fit `{fits}` (`bottom_crop`: the full-width bottom "
              "band of the training aspect ratio is fed and the pixels above it count as predicted "
              f"non-navigable) and scored at {_name(test)}'s label resolution. The prior alone is the PSV-Net 0% "
              f"checkpoint's prior applied to {_name(test)} the same way. Files: `domain_adaptation.md`, "
              "`.tex`, `.csv`.", "", *_frame_dependence(domain["frame"], config)]

    lines += [f"## Ablation: Net-I vs Net-II ({percent_text(percent(config.ablation_fraction))}% labels, "
              f"{config.ablation_reduction} metrics, percent; ours / paper)", ""]
    frame = ablation["frame"]
    header = ["", *[short for _, short in ABLATION_COLUMNS]]
    rows = []
    for rec in frame.to_dict("records"):
        cells = []
        for _, short in ABLATION_COLUMNS:
            ours = rec[short]
            paper = rec[f"paper_{short}"]
            fmt = "+.1f" if rec["row"] == "gain" else ".1f"
            ours_text = "missing" if ours is None or pd.isna(ours) else marked(format(ours, fmt), flag_names(rec))
            paper_text = "n/a" if paper is None or pd.isna(paper) else format(paper, fmt)
            cells.append(f"{ours_text} / {paper_text}")
        variant = "" if rec.get("method", "psv") == "psv" else f" ({METHOD_NAMES.get(rec['method'], rec['method'])})"
        rows.append([f"{_name(rec['dataset'])} {rec['row']}{variant}", *cells])
    lines += [markdown_table(header, rows), "Files: `ablation.md`, `.tex`, `.csv`.", ""]
    lines += ["Prior: the Net-I prior alone thresholded at 0.5 (the 0% checkpoint's); Net-I's output is the "
              "pseudo label (argmax of q); Net-II's is the mask rendered from the polyline (only E2 runs at "
              "inference); gain = Net-II - Net-I.", ""]

    lines += ["## Inference speed", ""]
    if speed["markdown"]:
        lines += [speed["markdown"], "What is timed: `Method.predict` on a batch of one already at the input size "
                  "(for PSV-Net E2 alone, as the paper times it; the baselines their whole network), the `speed` "
                  "stage's short run. The whole robot path from a raw depth frame (SNE at full resolution, resize, "
                  "E2, the mask rendered at label size: `psvnet.Predictor`) is slower; its figures are in "
                  "`docs/speed.md`, from `make bench` (`evals/bench_model.json`, `end_to_end`). "
                  f"The paper reports {PSV_FPS:g} frames/s for PSV-Net on an RTX 2080 Super. "
                  "Ours is measured on the machine that ran `psvnet bench` (see `speed.csv`).", ""]
    else:
        lines += ["No inference-speed measurements were given (`psvnet bench --json PATH`, then "
                  f"`psvnet report --speed PATH`). The paper reports {PSV_FPS:g} frames/s on an RTX 2080 Super.", ""]

    lines += _training_section(summary, training, config)

    lines += choices or []
    lines += ["## The paper's claims, checked on our numbers", "",
              "**not established**: the comparison rests on a collapsed or unconverged evaluation (named in the "
              "claim), so it is no evidence either way.", ""]
    lines += [f"- **{c['status']}**: {c['claim']} ({c['detail']})" for c in summary["claims"]] + [""]
    if summary.get("seed_claims"):
        lines += ["Over training seeds (a paired bootstrap 95 % interval over test images x seeds; **holds** only "
                  "when the whole interval is past the margin):", ""]
        lines += [f"- **{c['verdict']}**: {c['comparison']} on {c['dataset']}: {c['mean']:+.3f} "
                  f"[{c['low']:+.3f}, {c['high']:+.3f}], seeds {', '.join(str(s) for s in c['seeds'])}"
                  for c in summary["seed_claims"]] + [""]
    lines += seeds_section(studies or {})

    lines += routes or []

    lines += ["## Figures", "",
              "- `training_curves.png`: validation IoU and train loss against the optimiser step, one panel per "
              "dataset and method, one line per label fraction"]
    for dataset in config.curve_datasets:
        lines.append(f"- `qualitative_{dataset}.png`: RGB, GT, then S/O/P at each label fraction ({_name(dataset)})")
    lines += ["- `dataflow.png`: normal image, GT, prior, Net-I latent channel, pseudo label, Net-II output"
              + (f" ({summary['dataflow']['title']})" if summary.get("dataflow") else " (not built)"),
              "- `indoor_examples.png`: INDOOR image, normals, predicted region and polyline"
              + (f"; {summary['indoor']}" if summary.get("indoor") else " (none)"), ""]
    if summary["notes"]:
        lines += ["Notes:", ""] + [f"- {n}" for n in summary["notes"]] + [""]
    return "\n".join(lines)
