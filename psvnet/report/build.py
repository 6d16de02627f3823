"""``psvnet report``: the paper's figures and tables from the metrics files of ``psvnet evaluate``.

Files written under ``out`` (always all of them, so that ``dvc.yaml`` can declare them; a figure or
table whose inputs are missing says so):

    label_efficiency_<dataset>.png / .csv   mIoU vs % labels, one line per method (``curve_datasets``),
                                            the prior alone as a dashed line / ``prior`` rows
    domain_adaptation.md / .tex / .csv      KITTI -> ORFD, labels x (methods, prior alone), mIoU mean ± std
    ablation.md / .tex / .csv               PSV-Net prior alone, Net-I, Net-II: A, P, R, F, IoU (percent), gain
    training_runs.md / .csv                 one row per trained run of the curve datasets: budget, steps,
                                            epochs, wall time, final loss, best val IoU, selection, init
    training_curves.png                     validation IoU and train loss against the optimiser step
    qualitative_<dataset>.png               RGB, GT, then S/O/P at each label fraction
    dataflow.png                            normals, GT, prior, Net-I latent, pseudo label, Net-II output
    indoor_examples.png                     image, normals, predicted region, polyline
    speed.md / .csv                         inference speed of the methods (``psvnet bench --json``)
    README.md                               our numbers beside the paper's, data source, missing runs,
                                            the paper's claims checked on our numbers, training budgets,
                                            collapsed and unconverged runs
    summary.json                            data source, missing runs, warnings, claims, flagged runs
                                            (machine-readable)

A collapsed evaluation (near-constant predictions, :func:`psvnet.metrics.collapse_reason`) or an
unconverged one (its training record says ``converged`` False) is marked in every table cell, CSV
(``collapsed``, ``unconverged``, ``flag_reason``) and figure, and no claim resting on one is ``holds``.

Length (over ~350 lines): one function per figure/table the report declares, kept beside the list
above so the contract and its implementation read together.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from tqdm import tqdm

from psvdata.errors import DataError
from psvdata.io import read_json, write_json, write_text
from psvdata.layout import INDEX_FILE
from psvnet.metrics import navigable
from psvnet.report import figures, tables
from psvnet.report.collect import (
    DATASET_NAMES,
    METHOD_NAMES,
    PRIOR,
    PSV_METHODS,
    ROW_NAMES,
    RunKey,
    collect,
    committed_studies,
    key_for,
    percent,
    percent_text,
    prior_key,
    run_flags,
    trained,
)
from psvnet.report.readme import choices_section, readme
from psvnet.report.routes import ROUTES_DIR, route_runs, route_section

DataSource = Literal["synthetic", "real", "unknown"]


@dataclass(frozen=True)
class ReportConfig:
    """Parameters of ``psvnet report`` (params.yaml section ``report``).

    Attributes:
        methods: registry names, in table / figure order (S, O, P, P*).
        fractions: label fractions of the training matrix.
        curve_datasets: datasets of the label-efficiency curves and qualitative grids (train = test).
        domain_train, domain_test: the domain-adaptation pair (trained on, tested on).
        ablation_datasets: datasets of the Net-I vs Net-II table.
        ablation_fraction: label fraction of the PSV-Net run whose heads are compared.
        ablation_reduction: ``pooled`` (counts summed over the split) or ``per_image`` (mean).
        qualitative_frames, indoor_frames: example frames per grid.
        dataflow_split, dataflow_frame: the frame of the data-flow figure (None = first of the split).
        dataflow_method: the method the data-flow checkpoint must hold (PSV-Net: heads net1 and net2).
        data_source: which data produced the numbers; None = read from the metrics files.
        dpi: figure resolution.
    """

    methods: tuple[str, ...] = ("sne", "off", "psv", "psvx")
    fractions: tuple[float, ...] = (0.0, 0.01, 0.3, 1.0)
    curve_datasets: tuple[str, ...] = ("kitti", "cityscapes")
    domain_train: str = "kitti"
    domain_test: str = "orfd"
    ablation_datasets: tuple[str, ...] = ("kitti", "cityscapes")
    ablation_fraction: float = 0.0
    ablation_reduction: Literal["pooled", "per_image"] = "pooled"
    qualitative_frames: int = 3
    indoor_frames: int = 3
    dataflow_split: str = "test"
    dataflow_frame: str | None = None
    dataflow_method: str = "psv"
    data_source: DataSource | None = None
    dpi: int = 110


def expected_runs(config: ReportConfig) -> list[RunKey]:
    """Every evaluation the report draws on (the prior alone of each curve, domain and ablation dataset)."""
    keys = [key_for(m, d, d, f) for d in config.curve_datasets for m in config.methods for f in config.fractions]
    keys += [prior_key(d, d) for d in config.curve_datasets]
    keys += [key_for(m, config.domain_train, config.domain_test, f) for m in config.methods for f in config.fractions]
    keys += [prior_key(config.domain_train, config.domain_test)]
    keys += [key_for(m, d, d, config.ablation_fraction, h) for d in config.ablation_datasets
             for m in psv_methods(config) for h in ("net1", "net2")]
    keys += [prior_key(d, d) for d in config.ablation_datasets]
    return list(dict.fromkeys(keys))


def psv_methods(config: ReportConfig) -> tuple[str, ...]:
    """The PSV-Net variants among the report's methods (the paper's ``psv``, then "ours" ``psvx``)."""
    return tuple(m for m in PSV_METHODS if m in config.methods)


def dataflow_panels(checkpoint: str | Path, prepared: str | Path, config: ReportConfig
                    ) -> tuple[dict[str, np.ndarray], np.ndarray | None, str]:
    """Run both heads of a PSV-Net checkpoint on one frame; returns (panels, polyline, title).

    Panels (at the network input size): ``normals`` picture, ``gt`` colours, ``prior`` (from the
    checkpoint), ``latent`` (Net-I q, navigable channel), ``pseudo`` (argmax of q), ``rendered``
    (Net-II's hard rendered mask); the polyline is Net-II's (T, 2) vertices.
    """
    import torch

    from psvnet.checkpoint import load_method
    from psvnet.data import PreparedDataset
    from psvnet.evaluate import normals_image

    method, ckpt = load_method(checkpoint, expect_method=config.dataflow_method)
    data = PreparedDataset(prepared, config.dataflow_split, tuple(ckpt["input_size"]))
    names = [f.frame for f in data.frames]
    frame = config.dataflow_frame if config.dataflow_frame is not None else names[0]
    if frame not in names:
        raise DataError(Path(prepared) / INDEX_FILE, f"frame {frame!r} in split {config.dataflow_split!r}",
                        f"frames {names[:5]}{' ...' if len(names) > 5 else ''}")
    sample = data[names.index(frame)]
    batch = {k: v[None] for k, v in sample.items()}
    with torch.no_grad():
        net1 = method.predict(batch, head="net1")
        net2 = method.predict(batch, head="net2")
    latent = net1["prob"][0].float().numpy()
    panels = {"normals": normals_image(sample["normals"].numpy()), "latent": latent,
              "pseudo": navigable(latent).astype(np.float32), "rendered": net2["prob"][0].float().numpy()}
    if bool(sample["has_label"]):
        panels["gt"] = figures.label_colours(sample["label"].numpy().astype(np.uint8))
    if ckpt.get("prior") is not None:
        panels["prior"] = np.asarray(ckpt["prior"], np.float32)
    poly = net2.get("polyline")
    title = (f"Data flow of {METHOD_NAMES.get(ckpt['method'], ckpt['method'])} (trained on "
             f"{DATASET_NAMES.get(ckpt.get('dataset'), ckpt.get('dataset'))}, "
             f"{percent_text(percent(ckpt.get('label_fraction') or 0.0))}% labels) on frame {frame}")
    return panels, None if poly is None else poly[0].float().numpy(), title


def _data_source(config: ReportConfig, evals: dict[RunKey, dict]) -> str:
    if config.data_source is not None:
        return config.data_source
    sources = {m.get("data_source", "unknown") for m in evals.values()}
    return sources.pop() if len(sources) == 1 else "unknown"


def _indoor_text(key: RunKey, metrics: dict[str, Any]) -> str:
    """The report's line on INDOOR: its score against the synthetic generator's exact labels where the
    evaluation had them (``psvnet evaluate --truth``), else that the prepared frames carry none."""
    where = (f"the model was trained on {DATASET_NAMES.get(key.train, key.train)} and applied as is, with the "
             f"prior stored in its checkpoint {metrics['checkpoint']}")
    if metrics.get("per_image"):
        iou = metrics["per_image"]["iou"]
        return (f"{key.describe()}; {where}; scored against the synthetic generator's exact labels "
                f"({metrics.get('labels_from')}): mIoU {iou['mean']:.3f} +- {iou['std']:.3f} over {iou['n']} frames "
                "(0 % labels: where the frames it scores are its training frames, transductive)")
    return f"{key.describe()}; INDOOR has no labels, so {where}"


def report(sources: list[str | Path], out: str | Path, config: ReportConfig = ReportConfig(),
           speed: str | Path | None = None, dataflow_checkpoint: str | Path | None = None,
           dataflow_prepared: str | Path | None = None) -> dict[str, Any]:
    """Write every report file under ``out`` from the metrics files found in ``sources``.

    Args:
        sources: runs folders (searched recursively for metrics files) and/or metrics files.
        out: the reports folder.
        config: report parameters.
        speed: ``psvnet bench --json`` output (optional; absent or missing -> the table says so).
        dataflow_checkpoint, dataflow_prepared: a PSV-Net checkpoint and the prepared folder of the
            frame for the data-flow figure (optional).

    Returns:
        The summary written to ``summary.json``: ``data_source``, ``n_evaluations``, ``missing``
        (descriptions of the expected evaluations not found), ``warnings``, ``claims``, ``files``.
    """
    out = Path(out)
    evals, warnings = collect(list(sources))
    if (dataflow_checkpoint is None) != (dataflow_prepared is None):
        raise ValueError("the data-flow figure needs both --dataflow-checkpoint and --dataflow-prepared")
    flow = None  # run the data-flow checkpoint first: its errors come before any file is written
    if dataflow_checkpoint is not None and dataflow_prepared is not None:
        flow = dataflow_panels(dataflow_checkpoint, dataflow_prepared, config)
    missing = [k.describe() for k in expected_runs(config) if k not in evals]
    notes: list[str] = []
    written: list[Path] = []
    steps = tqdm(total=7, desc="report", unit="part")

    curves = {}
    for dataset in config.curve_datasets:
        frame = tables.miou_table(evals, dataset, dataset, config.methods, config.fractions)
        curves[dataset] = frame
        write_text(out / f"label_efficiency_{dataset}.csv", frame.to_csv(index=False))
        figures.label_efficiency(frame, dataset, config.methods, config.fractions,
                                 out / f"label_efficiency_{dataset}.png", config.dpi)
        written += [out / f"label_efficiency_{dataset}.csv", out / f"label_efficiency_{dataset}.png"]
    steps.update()

    in_domain = tables.miou_table(evals, config.domain_train, config.domain_train, config.methods, config.fractions)
    domain = tables.domain_adaptation(evals, config.methods, config.fractions, config.domain_train,
                                      config.domain_test)
    ablation = tables.ablation(evals, config.ablation_datasets, config.ablation_fraction, config.ablation_reduction,
                               psv_methods(config))
    speed_json = None
    if speed is not None and Path(speed).is_file():
        speed_json = read_json(speed)
    elif speed is not None:
        notes.append(f"speed file {speed} not found")
    speed_table = tables.speed(speed_json, config.methods)
    for name, table in (("domain_adaptation", domain), ("ablation", ablation)):
        write_text(out / f"{name}.md", table["markdown"])
        write_text(out / f"{name}.tex", table["latex"])
        write_text(out / f"{name}.csv", table["frame"].to_csv(index=False))
        written += [out / f"{name}.{ext}" for ext in ("md", "tex", "csv")]
    write_text(out / "speed.md", speed_table["markdown"] or "no inference-speed measurements were given "
                                                            "(`psvnet bench --json PATH`, then `--speed PATH`)\n")
    write_text(out / "speed.csv", speed_table["frame"].to_csv(index=False))
    written += [out / "speed.md", out / "speed.csv"]
    steps.update()

    runs = tables.training_runs(evals, config.curve_datasets, config.methods, config.fractions)
    write_text(out / "training_runs.md", training_markdown(runs))
    write_text(out / "training_runs.csv", runs["frame"].to_csv(index=False))
    notes += figures.training_curves(evals, config.curve_datasets, config.methods, config.fractions,
                                     out / "training_curves.png", config.dpi)
    written += [out / "training_runs.md", out / "training_runs.csv", out / "training_curves.png"]
    steps.update()

    for dataset in config.curve_datasets:
        notes += figures.qualitative_grid(evals, dataset, config.methods, config.fractions,
                                          config.qualitative_frames, out / f"qualitative_{dataset}.png", config.dpi)
        written.append(out / f"qualitative_{dataset}.png")
    steps.update()

    indoor = sorted((k for k in evals if k.test == "indoor" and evals[k].get("examples_dir")),
                    key=lambda k: (k.method != "psv", k))
    notes += figures.indoor_examples(evals[indoor[0]] if indoor else None, config.indoor_frames,
                                     out / "indoor_examples.png", config.dpi)
    written.append(out / "indoor_examples.png")
    if not indoor:
        missing.append("an INDOOR evaluation with saved examples (psvnet evaluate --dataset indoor --examples N)")
    steps.update()

    dataflow_info = None
    if flow is not None:
        figures.dataflow(*flow, out / "dataflow.png", config.dpi)
        dataflow_info = {"checkpoint": str(dataflow_checkpoint), "title": flow[2]}
    else:
        figures.message_figure(out / "dataflow.png", "Data-flow figure",
                               ["not built: pass --dataflow-checkpoint (a PSV-Net model.pt) and "
                                "--dataflow-prepared (its prepared folder)"], config.dpi)
        missing.append("the data-flow figure's PSV-Net checkpoint (--dataflow-checkpoint, --dataflow-prepared)")
    written.append(out / "dataflow.png")
    steps.update()

    data_source = _data_source(config, evals)
    claims = check_claims(curves, in_domain, domain["frame"], ablation["frame"], config)
    domain_fits = sorted({m["fit"] for k, m in evals.items()
                          if k.train == config.domain_train and k.test == config.domain_test})
    indoor_text = None if not indoor else _indoor_text(indoor[0], evals[indoor[0]])
    summary = {"data_source": data_source, "n_evaluations": len(evals), "missing": missing,
               "domain_fits": domain_fits, "indoor": indoor_text,
               "warnings": warnings, "notes": notes, "claims": claims, "flagged": flagged_runs(evals),
               "untrained": runs["untrained"], "dataflow": dataflow_info,
               "speed_methods": speed_table["present"], "files": sorted(p.name for p in [*written,
                                                                                         out / "README.md"])}
    studies = committed_studies(list(sources), list(config.curve_datasets))
    choices = choices_section(committed_studies(list(sources), list(config.curve_datasets), "tuning"),
                              committed_studies(list(sources), list(config.curve_datasets), "departures"))
    summary["seed_claims"] = [{**c, "seeds": s["seeds"], "source": s["_path"]}
                              for s in studies.values() for c in s["comparisons"]]
    routes = route_runs(out / ROUTES_DIR)  # psvnet plan --route --world W --out reports/planner_route/W/...
    summary["routes"] = [r for r in routes if not r["missing"]]
    write_text(out / "README.md", readme(summary, curves, domain, ablation, speed_table, runs["frame"], config,
                                         route_section(routes), studies, choices))
    write_json(out / "summary.json", summary)
    steps.update()
    steps.close()
    tqdm.write(f"report: {len(evals)} evaluations, {len(missing)} missing, {len(written) + 2} files -> {out}")
    return summary


def training_markdown(runs: dict[str, Any]) -> str:
    """``training_runs.md``: the per-run training table and the runs untrained by design."""
    lines = ["# Training runs", "",
             "One row per trained run of the label-efficiency datasets, from the training record stored in its "
             "checkpoint (steps and epochs made, wall time summed over epochs, train loss of the last epoch, best "
             "IoU on the held-out validation part of the training split, the epoch kept by checkpoint selection). "
             "Data: `training_runs.csv`; curves: `training_curves.png`.", "", runs["markdown"]]
    if runs["untrained"]:
        lines += ["Untrained by design (nothing to train at this label fraction; the seeded initial weights were "
                  "evaluated):", "", *[f"- {u}" for u in runs["untrained"]], ""]
    return "\n".join(lines)


def flagged_runs(evals: dict[RunKey, dict]) -> list[dict[str, Any]]:
    """Every collapsed or unconverged evaluation: ``run`` (description), ``flags`` (flag -> reason) and
    ``untrained`` (no optimiser step: a baseline at 0% labels, untrained by design)."""
    return [{"run": key.describe(), "flags": flags, "untrained": trained(evals[key]) is False}
            for key in sorted(evals, key=lambda k: (k.train, k.test, k.method, k.pct, k.head or ""))
            if (flags := run_flags(evals[key]))]


def _row(frame: pd.DataFrame, method: str, pct: float) -> pd.Series | None:
    row = frame[(frame["method"] == method) & (frame["label_percent"] == pct) & frame["present"]]
    return None if row.empty else row.iloc[0]


def _miou(frame: pd.DataFrame, method: str, pct: float) -> float | None:
    row = _row(frame, method, pct)
    return None if row is None else float(row["miou_mean"])


def _flagged(frame: pd.DataFrame, points: list[tuple[str, float]]) -> list[str]:
    """Why the evaluations at ``points`` (method, percent) of a mIoU table are not evidence."""
    out = []
    for method, pct in points:
        row = _row(frame, method, pct)
        if row is not None and isinstance(row["flag_reason"], str):
            where = DATASET_NAMES.get(row["train"], row["train"])
            if row["test"] != row["train"]:
                where += f" -> {DATASET_NAMES.get(row['test'], row['test'])}"
            label = ROW_NAMES.get(method, method) + ("" if method == PRIOR else f" {percent_text(pct)}%")
            out.append(f"{label} ({where}) {row['flag_reason']}")
    return out


def check_claims(curves: dict[str, pd.DataFrame], in_domain: pd.DataFrame, domain: pd.DataFrame,
                 ablation: pd.DataFrame, config: ReportConfig) -> list[dict[str, Any]]:
    """The paper's claims (issue 6 item 6) checked on our numbers, and PSV-Net at 0% against the prior alone.

    Each claim: ``claim``, ``status`` (``holds`` / ``does not hold`` / ``not measurable`` / ``not
    established``), ``detail``. A claim that rests on a collapsed or unconverged evaluation is ``not
    established`` whatever the comparison gives, and its detail names those runs and why. Baselines at
    0% labels are untrained networks by design and are left out of the label-improvement and
    domain-drop comparisons.
    """
    claims = []
    pcts = [percent(f) for f in config.fractions]
    variants = psv_methods(config)
    baselines = [m for m in config.methods if m not in PSV_METHODS]
    trained_pcts = [p for p in pcts if p > 0]
    for dataset, frame in curves.items():
        name = DATASET_NAMES.get(dataset, dataset)
        one = trained_pcts[0] if trained_pcts else None
        base = {m: _miou(frame, m, one) for m in baselines} if one is not None else {}
        prior = _miou(frame, PRIOR, pcts[0]) if pcts else None
        for psv in variants:
            label = METHOD_NAMES[psv]
            psv0 = _miou(frame, psv, 0.0)
            if psv0 is None or not base or any(v is None for v in base.values()):
                claims.append(_claim(f"{name}: {label} at 0% labels is above the baselines at the smallest "
                                     "labelled fraction", None, "missing runs"))
            else:
                detail = f"{label} 0%: {psv0:.3f}; " + ", ".join(f"{METHOD_NAMES[m]} {percent_text(one)}%: {v:.3f}"
                                                                 for m, v in base.items())
                claims.append(_claim(f"{name}: {label} at 0% labels is above the baselines at {percent_text(one)}%",
                                     psv0 > max(base.values()), detail,
                                     _flagged(frame, [(psv, 0.0), *[(m, one) for m in baselines]])))
            text = f"{name}: {label} at 0% labels beats the prior alone"
            if psv0 is None or prior is None:
                claims.append(_claim(text, None, "missing runs"))
            else:
                claims.append(_claim(text, psv0 > prior, f"{label} 0%: {psv0:.3f}, prior alone: {prior:.3f} "
                                     f"(gain {psv0 - prior:+.3f})", _flagged(frame, [(psv, 0.0), (PRIOR, pcts[0])])))
        for method in config.methods:
            points = [(p, _miou(frame, method, p)) for p in (pcts if method in PSV_METHODS else trained_pcts)]
            points = [(p, v) for p, v in points if v is not None]
            text = f"{name}: {METHOD_NAMES.get(method, method)} improves with labels"
            if len(points) < 2:
                claims.append(_claim(text, None, "fewer than two label fractions evaluated"))
                continue
            monotone = all(b[1] >= a[1] for a, b in zip(points, points[1:], strict=False))
            detail = ", ".join(f"{percent_text(p)}%: {v:.3f}" for p, v in points) + (
                "" if monotone else " (not monotone)")
            claims.append(_claim(text, points[-1][1] > points[0][1], detail,
                                 _flagged(frame, [(method, p) for p, _ in points])))
    for dataset, psv in [(d, m) for d in config.ablation_datasets for m in variants]:
        rows = ablation[(ablation["dataset"] == dataset) & (ablation["method"] == psv)].set_index("row")
        text = (f"{DATASET_NAMES.get(dataset, dataset)}: Net-II is not below Net-I (IoU)"
                + ("" if psv == "psv" else f", {METHOD_NAMES[psv]}"))
        if rows.empty or not (rows.loc["Net-I", "present"] and rows.loc["Net-II", "present"]):
            claims.append(_claim(text, None, "missing runs"))
        else:
            n1, n2 = rows.loc["Net-I", "IoU"], rows.loc["Net-II", "IoU"]
            flagged = [f"{row} ({DATASET_NAMES.get(dataset, dataset)}) {rows.loc[row, 'flag_reason']}"
                       for row in ("Net-I", "Net-II") if isinstance(rows.loc[row, "flag_reason"], str)]
            claims.append(_claim(text, n2 >= n1, f"Net-I {n1:.1f}, Net-II {n2:.1f}", flagged))
    drops, flagged = {}, {}
    for method in config.methods:
        diffs = [a - b for p in trained_pcts if (a := _miou(in_domain, method, p)) is not None
                 and (b := _miou(domain, method, p)) is not None]
        drops[method] = float(np.mean(diffs)) if diffs else None
        flagged[method] = (
            _flagged(in_domain, [(method, p) for p in trained_pcts if _miou(domain, method, p) is not None])
            + _flagged(domain, [(method, p) for p in trained_pcts if _miou(in_domain, method, p) is not None]))
    text = (f"{DATASET_NAMES.get(config.domain_train, config.domain_train)} -> "
            f"{DATASET_NAMES.get(config.domain_test, config.domain_test)} hurts the baselines more than PSV-Net "
            "(mean mIoU drop over the labelled fractions)")
    for psv in variants:
        claim = text if psv == "psv" else text.replace("than PSV-Net", f"than {METHOD_NAMES[psv]}")
        if drops.get(psv) is None or any(drops.get(m) is None for m in baselines):
            claims.append(_claim(claim, None, "missing runs"))
        else:
            detail = ", ".join(f"{METHOD_NAMES.get(m, m)} {drops[m]:+.3f}" for m in (psv, *baselines))
            claims.append(_claim(claim, all(drops[psv] < drops[m] for m in baselines), detail,
                                 [f for m in (*baselines, psv) for f in flagged[m]]))
    return claims


def _claim(text: str, holds: bool | None, detail: str, flagged: list[str] | None = None) -> dict[str, Any]:
    """A checked claim; one resting on ``flagged`` evaluations (collapsed / unconverged) is not established."""
    if holds is not None and flagged:
        return {"claim": text, "status": "not established",
                "detail": f"{detail}; the comparison would say {'holds' if holds else 'does not hold'}, but it "
                          f"rests on {'; '.join(flagged)}"}
    status = "not measurable" if holds is None else "holds" if holds else "does not hold"
    return {"claim": text, "status": status, "detail": detail}
