"""Tables of the report: label efficiency, domain adaptation, ablation, inference speed.

Each table is built as a long pandas DataFrame (the CSV) and rendered to Markdown / LaTeX in the
paper's layout. A missing evaluation is a row with ``present = False`` and a ``missing`` cell.
"""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

from psvnet.report.collect import DATASET_NAMES, METHOD_NAMES, RunKey, key_for, percent, percent_text
from psvnet.report.paper import ABLATION, DOMAIN_ADAPTATION

ABLATION_COLUMNS = (("accuracy", "A"), ("precision", "P"), ("recall", "R"), ("f", "F"), ("iou", "IoU"))
MISSING = "missing"


def _per_image_iou(metrics: dict[str, Any] | None) -> tuple[float | None, float | None]:
    if metrics is None or metrics.get("per_image") is None:
        return None, None
    iou = metrics["per_image"]["iou"]
    return iou["mean"], iou["std"]


def miou_table(evals: dict[RunKey, dict], train: str, test: str, methods: tuple[str, ...],
               fractions: tuple[float, ...]) -> pd.DataFrame:
    """Long table of per-image mIoU (mean, std) and pooled IoU for methods x label fractions.

    Columns: train, test, method, label_percent, miou_mean, miou_std, pooled_iou, n_images, present.
    """
    rows = []
    for method in methods:
        for fraction in fractions:
            metrics = evals.get(key_for(method, train, test, fraction))
            mean, std = _per_image_iou(metrics)
            pooled = None if metrics is None or metrics.get("pooled") is None else metrics["pooled"]["iou"]
            rows.append({"train": train, "test": test, "method": method, "label_percent": percent(fraction),
                         "miou_mean": mean, "miou_std": std, "pooled_iou": pooled,
                         "n_images": None if metrics is None else metrics["n_images"],
                         "present": metrics is not None and mean is not None})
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
    """Domain-adaptation table (rows label fractions, columns methods; cells mIoU mean ± std).

    Returns:
        ``frame`` (long DataFrame with the paper's values beside ours), ``markdown``, ``latex``.
    """
    frame = miou_table(evals, train, test, methods, fractions)
    frame["paper_mean"] = [DOMAIN_ADAPTATION.get(m, {}).get(p, (None, None))[0]
                           for m, p in zip(frame["method"], frame["label_percent"], strict=True)]
    frame["paper_std"] = [DOMAIN_ADAPTATION.get(m, {}).get(p, (None, None))[1]
                          for m, p in zip(frame["method"], frame["label_percent"], strict=True)]
    header = ["labels", *[METHOD_NAMES.get(m, m) for m in methods]]
    rows, latex_rows = [], []
    for fraction in fractions:
        cells = frame[frame["label_percent"] == percent(fraction)].set_index("method")
        rows.append([f"{percent_text(percent(fraction))}%",
                     *[mean_std_text(_none(cells.loc[m, "miou_mean"]), _none(cells.loc[m, "miou_std"]))
                       for m in methods]])
        latex_rows.append([f"{percent_text(percent(fraction))}%",
                           *[mean_std_text(_none(cells.loc[m, "miou_mean"]), _none(cells.loc[m, "miou_std"]),
                                           latex=True) for m in methods]])
    caption = f"Domain adaptation {train} -> {test}: mIoU (mean ± std over images)"
    return {"frame": frame, "markdown": markdown_table(header, rows),
            "latex": latex_table(header, latex_rows, caption, "tab:domain_adaptation")}


def _none(value: Any) -> Any:
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else value


def ablation(evals: dict[RunKey, dict], datasets: tuple[str, ...], fraction: float,
             reduction: str = "pooled") -> dict[str, Any]:
    """Ablation table Net-I vs Net-II of PSV-Net (percent) with the gain, per dataset.

    Args:
        fraction: label fraction of the PSV run whose two heads are compared.
        reduction: ``pooled`` (counts summed over the split, the KITTI convention) or ``per_image``.

    Returns:
        ``frame`` (long: dataset, row, metric columns, paper columns, present), ``markdown``, ``latex``.
    """
    records, rows = [], []
    names = [short for _, short in ABLATION_COLUMNS]
    for dataset in datasets:
        values = {}
        for head in ("net1", "net2"):
            metrics = evals.get(RunKey("psv", dataset, dataset, percent(fraction), head))
            got = None if metrics is None else metrics.get(reduction)
            values[head] = None if got is None else {
                m: (None if (v := (got[m] if reduction == "pooled" else got[m]["mean"])) is None else 100.0 * v)
                for m, _ in ABLATION_COLUMNS}
        gain = None if values["net1"] is None or values["net2"] is None else {
            m: None if values["net1"][m] is None or values["net2"][m] is None else values["net2"][m] - values["net1"][m]
            for m, _ in ABLATION_COLUMNS}
        for row, vals in (("Net-I", values["net1"]), ("Net-II", values["net2"]), ("gain", gain)):
            paper = ABLATION.get(dataset, {})
            paper_vals = ({m: paper["net2"][m] - paper["net1"][m] for m, _ in ABLATION_COLUMNS} if row == "gain"
                          and paper else paper.get({"Net-I": "net1", "Net-II": "net2"}.get(row, ""), {}))
            rec = {"dataset": dataset, "row": row, "present": vals is not None}
            for metric, short in ABLATION_COLUMNS:
                rec[short] = None if vals is None else vals[metric]
                rec[f"paper_{short}"] = paper_vals.get(metric)
            records.append(rec)
            ours = [MISSING if vals is None or vals[m] is None else f"{vals[m]:+.1f}" if row == "gain"
                    else f"{vals[m]:.1f}" for m, _ in ABLATION_COLUMNS]
            rows.append([f"{DATASET_NAMES.get(dataset, dataset)} {row}", *ours])
    header = ["", *names]
    caption = (f"Ablation Net-I vs Net-II of PSV-Net ({percent_text(percent(fraction))}% labels, {reduction} "
               "metrics, percent)")
    return {"frame": pd.DataFrame(records), "markdown": markdown_table(header, rows),
            "latex": latex_table(header, rows, caption, "tab:ablation")}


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
