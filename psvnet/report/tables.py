"""Tables of the report: label efficiency, domain adaptation, ablation, training runs, inference speed.

Each table is built as a long pandas DataFrame (the CSV) and rendered to Markdown / LaTeX in the
paper's layout. A missing evaluation is a row with ``present = False`` and a ``missing`` cell. Every
row of an evaluation carries ``collapsed``, ``unconverged`` and ``flag_reason``
(:func:`psvnet.report.collect.run_flags`), and its cells say so, e.g. ``0.341 ± 0.059 (collapsed)``.
The prior alone (:data:`~psvnet.report.collect.PRIOR`) is a row of the label-efficiency and
domain-adaptation tables with the same value under every label fraction.
"""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

from psvnet.report.collect import (
    DATASET_NAMES,
    FLAGS,
    METHOD_NAMES,
    PRIOR,
    PSV_METHODS,
    ROW_NAMES,
    RunKey,
    frame_independent,
    key_for,
    percent,
    percent_text,
    prior_key,
    run_flags,
    trained,
)
from psvnet.report.paper import ABLATION, DOMAIN_ADAPTATION

ABLATION_COLUMNS = (("accuracy", "A"), ("precision", "P"), ("recall", "R"), ("f", "F"), ("iou", "IoU"))
MISSING = "missing"
TRAINING_COLUMNS = (("method", "method"), ("dataset", "dataset"), ("label_percent", "labels"),
                    ("labelled_frames", "labelled frames"), ("steps", "steps"), ("epochs", "epochs"),
                    ("batch_size", "batch"), ("wall_s", "wall time s"), ("final_train_loss", "final train loss"),
                    ("best_val_iou", "best val IoU"), ("selected_epoch", "selected epoch"), ("select", "select"),
                    ("initialisation", "initialisation"), ("converged", "converged"), ("collapsed", "collapsed"))
TRAINING_EXTRA = ("budget", "convergence", "training_record")


def _per_image_iou(metrics: dict[str, Any] | None) -> tuple[float | None, float | None]:
    if metrics is None or metrics.get("per_image") is None:
        return None, None
    iou = metrics["per_image"]["iou"]
    return iou["mean"], iou["std"]


def flag_columns(metrics: dict[str, Any] | None) -> dict[str, Any]:
    """The ``collapsed``, ``unconverged`` and ``flag_reason`` cells of an evaluation's rows, and its
    frame dependence: ``pairwise_iou`` (predictions across test frames), ``pairwise_iou_gt`` and
    ``frame_independent`` (:func:`psvnet.report.collect.frame_independent`; not part of ``flag_reason``)."""
    flags = {} if metrics is None else run_flags(metrics)
    diagnostics = (metrics or {}).get("diagnostics") or {}
    return {"collapsed": "collapsed" in flags, "unconverged": "unconverged" in flags,
            "flag_reason": "; ".join(f"{k}: {v}" for k, v in flags.items()) or None,
            "pairwise_iou": diagnostics.get("pairwise_iou_pred"), "pairwise_iou_gt": diagnostics.get("pairwise_iou_gt"),
            "frame_independent": frame_independent(metrics) is not None}


def flag_names(record: Any) -> list[str]:
    """The flags (``collapsed``, ``unconverged``, ``frame-independent``) set on a table row (dict or Series)."""
    def set_(name: str) -> bool:  # a column missing from a DataFrame row reads NaN, which is no flag
        value = record.get(name, False)
        return bool(value) and not (isinstance(value, float) and math.isnan(value))

    names = [name for name in FLAGS if set_(name)]
    return names + (["frame-independent"] if set_("frame_independent") else [])


def marked(text: str, flags: list[str]) -> str:
    """``text (collapsed, unconverged)``; unchanged without flags or for a missing cell."""
    return text if not flags or text == MISSING else f"{text} ({', '.join(flags)})"


def _miou_row(train: str, test: str, method: str, fraction: float, metrics: dict[str, Any] | None) -> dict:
    mean, std = _per_image_iou(metrics)
    pooled = None if metrics is None or metrics.get("pooled") is None else metrics["pooled"]["iou"]
    return {"train": train, "test": test, "method": method, "label_percent": percent(fraction),
            "miou_mean": mean, "miou_std": std, "pooled_iou": pooled,
            "n_images": None if metrics is None else metrics["n_images"],
            "present": metrics is not None and mean is not None, **flag_columns(metrics)}


def miou_table(evals: dict[RunKey, dict], train: str, test: str, methods: tuple[str, ...],
               fractions: tuple[float, ...]) -> pd.DataFrame:
    """Long table of per-image mIoU (mean, std) and pooled IoU for methods x label fractions, then the
    prior alone (method ``prior``, the one evaluation repeated under every fraction).

    Columns: train, test, method, label_percent, miou_mean, miou_std, pooled_iou, n_images, present,
    collapsed, unconverged, flag_reason, pairwise_iou, pairwise_iou_gt, frame_independent.
    """
    rows = [_miou_row(train, test, method, fraction, evals.get(key_for(method, train, test, fraction)))
            for method in methods for fraction in fractions]
    prior = evals.get(prior_key(train, test))
    rows += [_miou_row(train, test, PRIOR, fraction, prior) for fraction in fractions]
    return pd.DataFrame(rows)


def mean_std_text(mean: float | None, std: float | None, digits: int = 3, latex: bool = False) -> str:
    """``0.762 +- 0.038`` (LaTeX: ``$0.762 \\pm 0.038$``); ``missing`` for None."""
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return MISSING
    pm = r" \pm " if latex else " ± "
    text = f"{mean:.{digits}f}{pm}{std:.{digits}f}"
    return f"${text}$" if latex else text


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def latex_table(header: list[str], rows: list[list[str]], caption: str, label: str) -> str:
    """A booktabs LaTeX table (``\\usepackage{booktabs}``)."""
    def esc(s: str) -> str:
        return s if s.startswith("$") else s.replace("%", r"\%").replace("_", r"\_").replace("±", r"$\pm$")
    spec = "l" + "c" * (len(header) - 1)
    body = [" & ".join(esc(c) for c in row) + r" \\" for row in rows]
    return "\n".join([r"\begin{table}[t]", r"\centering", rf"\caption{{{esc(caption)}}}", rf"\label{{{label}}}",
                      rf"\begin{{tabular}}{{{spec}}}", r"\toprule", " & ".join(esc(h) for h in header) + r" \\",
                      r"\midrule", *body, r"\bottomrule", r"\end{tabular}", r"\end{table}"]) + "\n"


def domain_adaptation(evals: dict[RunKey, dict], methods: tuple[str, ...], fractions: tuple[float, ...],
                      train: str = "kitti", test: str = "orfd") -> dict[str, Any]:
    """Domain-adaptation table (rows label fractions, columns methods then the prior alone; cells mIoU
    mean ± std, marked when collapsed or unconverged).

    Returns:
        ``frame`` (long DataFrame with the paper's values beside ours), ``markdown``, ``latex``.
    """
    frame = miou_table(evals, train, test, methods, fractions)
    frame["paper_mean"] = [DOMAIN_ADAPTATION.get(m, {}).get(p, (None, None))[0]
                           for m, p in zip(frame["method"], frame["label_percent"], strict=True)]
    frame["paper_std"] = [DOMAIN_ADAPTATION.get(m, {}).get(p, (None, None))[1]
                          for m, p in zip(frame["method"], frame["label_percent"], strict=True)]
    columns = (*methods, PRIOR)
    header = ["labels", *[ROW_NAMES.get(m, m) for m in columns]]
    rows, latex_rows = [], []
    for fraction in fractions:
        cells = frame[frame["label_percent"] == percent(fraction)].set_index("method")
        for latex, out in ((False, rows), (True, latex_rows)):
            out.append([f"{percent_text(percent(fraction))}%", *[
                marked(mean_std_text(missing_as_none(cells.loc[m, "miou_mean"]),
                                     missing_as_none(cells.loc[m, "miou_std"]), latex=latex),
                       flag_names(cells.loc[m])) for m in columns]])
    caption = (f"Domain adaptation {train} -> {test}: mIoU (mean ± std over images); the prior alone does not "
               "depend on the label fraction")
    return {"frame": frame, "markdown": markdown_table(header, rows),
            "latex": latex_table(header, latex_rows, caption, "tab:domain_adaptation")}


def missing_as_none(value: Any) -> Any:
    """A table cell's value, None where it is missing (None or NaN: not measured)."""
    return None if value is None or pd.isna(value) else value


def ablation(evals: dict[RunKey, dict], datasets: tuple[str, ...], fraction: float,
             reduction: str = "pooled", methods: tuple[str, ...] = ("psv",)) -> dict[str, Any]:
    """Ablation table of PSV-Net, per dataset and PSV-Net variant of ``methods`` (the paper's ``psv``, "ours"
    ``psvx``): the prior alone, Net-I, Net-II (percent) and the gain Net-II - Net-I (flagged when either
    head's evaluation is).

    Args:
        fraction: label fraction of the PSV run whose two heads are compared (the prior is the 0% run's).
        reduction: ``pooled`` (counts summed over the split, the KITTI convention) or ``per_image``.

    Returns:
        ``frame`` (long: dataset, method, row, metric columns, paper columns, present, flag columns),
        ``markdown``, ``latex``.
    """
    records, rows = [], []
    names = [short for _, short in ABLATION_COLUMNS]
    for dataset, method in [(d, m) for d in datasets for m in methods if m in PSV_METHODS]:
        values, flags = {}, {}
        keys = {"prior": prior_key(dataset, dataset),
                **{h: RunKey(method, dataset, dataset, percent(fraction), h) for h in ("net1", "net2")}}
        for head, key in keys.items():
            metrics = evals.get(key)
            got = None if metrics is None else metrics.get(reduction)
            values[head] = None if got is None else {
                m: (None if (v := (got[m] if reduction == "pooled" else got[m]["mean"])) is None else 100.0 * v)
                for m, _ in ABLATION_COLUMNS}
            flags[head] = flag_columns(metrics)
        values["gain"] = None if values["net1"] is None or values["net2"] is None else {
            m: None if values["net1"][m] is None or values["net2"][m] is None else values["net2"][m] - values["net1"][m]
            for m, _ in ABLATION_COLUMNS}
        flags["gain"] = {name: flags["net1"][name] or flags["net2"][name] for name in (*FLAGS, "frame_independent")}
        flags["gain"]["flag_reason"] = "; ".join(f"{r}: {flags[h]['flag_reason']}" for h, r in
                                                 (("net1", "Net-I"), ("net2", "Net-II"))
                                                 if flags[h]["flag_reason"]) or None
        paper = ABLATION.get(dataset, {}) if method == "psv" else {}
        variant = "" if method == "psv" else f" ({METHOD_NAMES.get(method, method)})"
        for row, head in (("Prior", "prior"), ("Net-I", "net1"), ("Net-II", "net2"), ("gain", "gain")):
            vals = values[head]
            paper_vals = ({m: paper["net2"][m] - paper["net1"][m] for m, _ in ABLATION_COLUMNS} if row == "gain"
                          and paper else paper.get(head, {}))
            rec = {"dataset": dataset, "method": method, "row": row, "present": vals is not None}
            for metric, short in ABLATION_COLUMNS:
                rec[short] = None if vals is None else vals[metric]
                rec[f"paper_{short}"] = paper_vals.get(metric)
            rec.update(flags[head])
            records.append(rec)
            ours = [marked(MISSING if vals is None or vals[m] is None else f"{vals[m]:+.1f}" if row == "gain"
                           else f"{vals[m]:.1f}", flag_names(rec)) for m, _ in ABLATION_COLUMNS]
            rows.append([f"{DATASET_NAMES.get(dataset, dataset)} {row}{variant}", *ours])
    header = ["", *names]
    caption = (f"Ablation of PSV-Net: the prior alone, Net-I and Net-II ({percent_text(percent(fraction))}% labels, "
               f"{reduction} metrics, percent)")
    return {"frame": pd.DataFrame(records), "markdown": markdown_table(header, rows),
            "latex": latex_table(header, rows, caption, "tab:ablation")}


def training_runs(evals: dict[RunKey, dict], datasets: tuple[str, ...], methods: tuple[str, ...],
                  fractions: tuple[float, ...]) -> dict[str, Any]:
    """One row per trained evaluation of the curve datasets (train = test, the method's default head),
    from the ``training`` record of its metrics file (:func:`psvnet.train_monitor.training_summary`).

    Runs untrained by design (no optimiser step: the baselines at 0% labels) are left out and listed
    in ``untrained``; an old metrics file without a training record is a row of ``unknown`` cells.

    Returns:
        ``frame`` (CSV columns of :data:`TRAINING_COLUMNS`, then budget, convergence, training_record),
        ``markdown`` and ``untrained`` (run descriptions).
    """
    records, untrained = [], []
    for dataset in datasets:
        for method in methods:
            for fraction in fractions:
                key = key_for(method, dataset, dataset, fraction)
                metrics = evals.get(key)
                if metrics is None:
                    continue
                if trained(metrics) is False:
                    untrained.append(key.describe())
                    continue
                record = metrics.get("training") or {}
                rec = {column: record.get(column) for column, _ in TRAINING_COLUMNS}
                rec.update(method=method, dataset=dataset, label_percent=key.pct,
                           collapsed=bool(metrics.get("collapsed")), budget=record.get("budget"),
                           convergence=record.get("convergence"), training_record=bool(record))
                records.append(rec)
    frame = pd.DataFrame(records, columns=[c for c, _ in TRAINING_COLUMNS] + list(TRAINING_EXTRA), dtype=object)
    rows = [[_training_cell(column, rec) for column, _ in TRAINING_COLUMNS] for rec in records]
    return {"frame": frame, "markdown": markdown_table([h for _, h in TRAINING_COLUMNS], rows),
            "untrained": untrained}


def _training_cell(column: str, rec: dict[str, Any]) -> str:
    value = rec[column]
    if column == "method":
        return METHOD_NAMES.get(value, value)
    if column == "dataset":
        return DATASET_NAMES.get(value, value)
    if column == "label_percent":
        return f"{percent_text(value)}%"
    if column == "collapsed":
        return "**yes**" if value else "no"
    if not rec["training_record"]:
        return "unknown"
    if column == "converged":
        return "n/a" if value is None else "yes" if value else "**no**"
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.1f}" if column == "wall_s" else f"{value:.3f}"
    return str(value)


def speed(speed_json: dict[str, Any] | None, methods: tuple[str, ...]) -> dict[str, Any]:
    """Inference-speed table from ``psvnet bench --json`` (its ``inference`` rows: ``method``,
    ``label``, ``size`` "HxW", ``params_m``, ``fps``): one row per measured variant of ``methods``,
    the parameter count and one frames-per-second column per size."""
    records = [r for r in (speed_json or {}).get("inference", []) if isinstance(r, dict) and r.get("method") in methods]
    sizes = list(dict.fromkeys(r["size"] for r in records))
    labels = list(dict.fromkeys(r["label"] for r in records))
    by = {(r["label"], r["size"]): r for r in records}
    table_rows, frame_rows = [], []
    for label in labels:
        cells = [by.get((label, s)) for s in sizes]
        params = next((c["params_m"] for c in cells if c and "params_m" in c), None)
        fps = [c["fps"] if c and "fps" in c else None for c in cells]
        table_rows.append([label, MISSING if params is None else f"{params:.1f}",
                           *[MISSING if f is None else f"{f:.2f}" for f in fps]])
        method = next(c["method"] for c in cells if c)
        frame_rows.append({"method": method, "label": label, "params_m": params,
                           **{f"fps_{s}": f for s, f in zip(sizes, fps, strict=True)}})
    header = ["method", "parameters (M)", *[f"fps at {s}" for s in sizes]]
    present = sorted({r["method"] for r in records if "fps" in r})
    return {"frame": pd.DataFrame(frame_rows, columns=["method", "label", "params_m", *[f"fps_{s}" for s in sizes]]),
            "markdown": markdown_table(header, table_rows) if table_rows else "", "columns": header,
            "present": present}
