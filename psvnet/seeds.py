"""``psvnet seeds``: the PSV-Net rows at 0 % labels over several training seeds, judged with intervals.

For each PSV-Net method (``psv``, the paper's; ``psvx``, ours) and each training seed, train at 0 % labels
with the profile's settings (the run of seed 0 is the pipeline's own ``train`` run, retrained) and score
Net-II and Net-I on the test split; the seed-free references (the prior's 0.5 region, the training-free
``barrier`` cue) once. Optionally the KITTI-trained Net-II also on another dataset's test split
(``cross``: e.g. KITTI -> ORFD, bottom crop as the ``cross-evaluate`` stage). Every comparison is a paired
bootstrap over test images x seeds (:mod:`psvnet.intervals`); nothing here is chosen, the test split only
reports. The per-image scores, pairwise IoU (frame dependence) and each run's convergence flag are kept.

Outputs: ``out`` (JSON) and ``out`` with suffix ``.md`` (the tables the README quotes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from psvdata.io import write_json, write_text
from psvnet.evaluate import EvaluateConfig, evaluate, side_paths
from psvnet.intervals import paired_bootstrap, verdict
from psvnet.train import train
from psvnet.train_config import load_train_config

HEADS = ("net2", "net1")
REFERENCES = ("prior",)  # seed- and method-free; each method's own training-free cue: "barrier:<method>"
PRIOR_MARGIN = 0.05  # the PSV-Net issue's bar: Net-II >= the prior + 0.05
PAIRWISE_MARGIN = 0.10  # and pairwise IoU within 0.10 of the GT's (0.15 across datasets)
CROSS_PAIRWISE_MARGIN = 0.15


def _score(checkpoint: Path, prepared: str, dataset: str, out: Path, head: str, fit: str) -> dict[str, Any]:
    """Evaluate one head; its per-image IoU (frame order of the split), pairwise IoU and training flag."""
    metrics = evaluate(checkpoint, prepared, dataset, out,
                       EvaluateConfig(split="test", head=head, fit=fit, kitti_bev=False, examples=0))
    table = pd.read_csv(side_paths(out)["per_image"])
    diagnostics = metrics.get("diagnostics") or {}
    return {"frames": [str(f) for f in table["frame"]], "iou": [float(v) for v in table["iou"]],
            "pairwise_iou": diagnostics.get("pairwise_iou_pred"), "gt_pairwise_iou": diagnostics.get("pairwise_iou_gt"),
            "converged": (metrics.get("training") or {}).get("converged")}


def run_seeds(params_path: str | Path | None, dataset: str, methods: tuple[str, ...], seeds: tuple[int, ...],
              out: str | Path, runs: str | Path, cross: dict[str, str] | None = None) -> dict[str, Any]:
    """Train every (method, seed) at 0 % labels, score it on test, and write the tables to ``out``.

    Args:
        methods: PSV-Net methods (``psv``, ``psvx``); seeds: training seeds (the label seed stays fixed).
        cross: ``{dataset: prepared folder}`` of other test sets for Net-II (bottom crop).

    Returns:
        ``{"dataset", "seeds", "split": "test", "frames", "gt_pairwise_iou", "references": {head: scores},
        "methods": {method: {"runs": [{seed, converged, heads: {head: scores}, cross: {...}}]}},
        "comparisons": [{"comparison", "dataset", "margin", "mean", "low", "high", "verdict"}]}``.
    """
    out, runs = Path(out), Path(runs)
    cross = dict(cross or {})
    references: dict[str, dict[str, Any]] = {}
    result: dict[str, Any] = {"dataset": dataset, "seeds": list(seeds), "split": "test", "methods": {}}
    for method in methods:
        records = []
        for seed in seeds:
            run = runs / method / f"seed{seed}"
            config = load_train_config(params_path, {"dataset": dataset, "method": method, "labels": 0.0,
                                                     "seed": seed, "out": str(run)})
            train(config)
            checkpoint = run / "model.pt"
            heads = {h: _score(checkpoint, config.prepared, dataset, run / f"test_{h}.json", h, "resize")
                     for h in HEADS}
            for head in (*REFERENCES, "barrier"):
                key = head if head in REFERENCES else f"{head}:{method}"  # the cue its config reads
                if key not in references:
                    references[key] = _score(checkpoint, config.prepared, dataset, run / f"test_{head}.json",
                                             head, "resize")
            crossed = {}
            for name, prepared in cross.items():
                crossed[name] = {"net2": _score(checkpoint, prepared, name, run / f"{name}_net2.json", "net2",
                                                "bottom_crop")}
                if f"{name}:prior" not in references:
                    references[f"{name}:prior"] = _score(checkpoint, prepared, name, run / f"{name}_prior.json",
                                                         "prior", "bottom_crop")
                if f"{name}:barrier:{method}" not in references:
                    references[f"{name}:barrier:{method}"] = _score(checkpoint, prepared, name,
                                                                    run / f"{name}_barrier.json", "barrier",
                                                                    "bottom_crop")
            records.append({"seed": seed, "converged": heads["net2"]["converged"], "heads": heads, "cross": crossed})
        result["methods"][method] = {"runs": records}
    frames = references["prior"]["frames"]
    for method, entry in result["methods"].items():
        for record in entry["runs"]:
            scored = [(head, s, frames) for head, s in record["heads"].items()]
            scored += [(name, s["net2"], references[f"{name}:prior"]["frames"]) for name, s in record["cross"].items()]
            for head, scores, expected in scored:
                if scores["frames"] != expected:
                    raise ValueError(f"seeds: {method} seed {record['seed']} {head} scored other frames than the prior")
    result.update({"frames": frames, "gt_pairwise_iou": references["prior"]["gt_pairwise_iou"],
                   "references": references, "cross": sorted(cross)})
    result["comparisons"] = comparisons(result)
    write_json(out, result)
    write_text(out.with_suffix(".md"), seeds_markdown(result))
    return result


def _per_seed(result: dict[str, Any], method: str, head: str, cross: str | None = None) -> np.ndarray:
    runs = result["methods"][method]["runs"]
    return np.array([(r["cross"][cross] if cross else r["heads"])[head]["iou"] for r in runs])


def comparisons(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The claims of the PSV-Net and evidence issues, each a paired bootstrap with a verdict."""
    rows: list[dict[str, Any]] = []
    dataset, refs = result["dataset"], result["references"]

    def add(text: str, a: Any, b: Any, margin: float = 0.0, where: str = dataset) -> None:
        interval = paired_bootstrap(a, b)
        rows.append({"comparison": text, "dataset": where, "margin": margin, **interval,
                     "verdict": verdict(interval, margin)})

    methods = list(result["methods"])
    for method in methods:
        net2 = _per_seed(result, method, "net2")
        add(f"{method} Net-II - prior (margin +{PRIOR_MARGIN})", net2, refs["prior"]["iou"], PRIOR_MARGIN)
        add(f"{method} Net-II - {method} Net-I", net2, _per_seed(result, method, "net1"))
        add(f"{method} Net-II - its barrier cue (no training)", net2, refs[f"barrier:{method}"]["iou"])
        for name in result.get("cross", []):
            add(f"{method} Net-II - prior", _per_seed(result, method, "net2", name),
                refs[f"{name}:prior"]["iou"], 0.0, f"{dataset} -> {name}")
            add(f"{method} Net-II - its barrier cue (no training)", _per_seed(result, method, "net2", name),
                refs[f"{name}:barrier:{method}"]["iou"], 0.0, f"{dataset} -> {name}")
    if "psv" in methods and "psvx" in methods:
        add("psvx Net-II - psv Net-II", _per_seed(result, "psvx", "net2"), _per_seed(result, "psv", "net2"))
        for name in result.get("cross", []):
            add("psvx Net-II - psv Net-II", _per_seed(result, "psvx", "net2", name),
                _per_seed(result, "psv", "net2", name), 0.0, f"{dataset} -> {name}")
    return rows


def _mean(values: list[Any]) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _seed_means(table: np.ndarray) -> str:
    return " / ".join(f"{v:.3f}" for v in table.mean(axis=1))


def _cell(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def seeds_markdown(result: dict[str, Any]) -> str:
    """Per-method means over seeds (mIoU, pairwise IoU, convergence) and the comparisons with intervals."""
    refs, gt = result["references"], result.get("gt_pairwise_iou")
    seeds = ", ".join(str(s) for s in result["seeds"])
    lines = [f"PSV-Net at 0 % labels, {result['dataset']}, test split ({len(result['frames'])} images), training "
             f"seeds {seeds}; GT pairwise IoU {_cell(gt)}. mIoU = per-image IoU averaged over images and seeds; "
             "pairwise = mean IoU between the masks of different frames (frame dependence; the bar of the PSV-Net "
             f"issue: within {PAIRWISE_MARGIN} of the GT's).", "",
             "| row | mIoU | per seed | pairwise | runs converged |", "|---|---|---|---|---|"]
    for key in (*REFERENCES, *(f"barrier:{m}" for m in result["methods"])):
        name = key if key in REFERENCES else f"{key.split(':')[1]}'s barrier cue"
        lines.append(f"| {name} (no training) | {np.mean(refs[key]['iou']):.3f} | n/a | "
                     f"{_cell(refs[key]['pairwise_iou'])} | n/a |")
    for method, entry in result["methods"].items():
        runs = entry["runs"]
        done = sum(1 for r in runs if r["converged"])
        for head in HEADS:
            table = _per_seed(result, method, head)
            lines.append(f"| {method} {head} | {table.mean():.3f} | {_seed_means(table)} | "
                         f"{_cell(_mean([r['heads'][head]['pairwise_iou'] for r in runs]))} | {done} of {len(runs)} |")
        for name in result.get("cross", []):
            cross_gt = refs[f"{name}:prior"]["gt_pairwise_iou"]
            table = _per_seed(result, method, "net2", name)
            lines.append(f"| {method} net2, {result['dataset']} -> {name} (GT pairwise {_cell(cross_gt)}) | "
                         f"{table.mean():.3f} | {_seed_means(table)} | "
                         f"{_cell(_mean([r['cross'][name]['net2']['pairwise_iou'] for r in runs]))} | "
                         f"{done} of {len(runs)} |")
    for name in result.get("cross", []):
        for key in (f"{name}:prior", *(f"{name}:barrier:{m}" for m in result["methods"])):
            ref = refs[key]
            what = "prior" if key.endswith(":prior") else f"{key.split(':')[2]}'s barrier cue"
            lines.append(f"| {what} (no training), {result['dataset']} -> {name} | {np.mean(ref['iou']):.3f} | n/a | "
                         f"{_cell(ref['pairwise_iou'])} | n/a |")
    lines += ["", "Paired bootstrap over test images x seeds (10 000 replicates, 95 % percentile interval); "
              "\"holds\" only when the whole interval is above the margin.", "",
              "| comparison | test set | mean | 95 % interval | verdict |", "|---|---|---|---|---|"]
    lines += [f"| {c['comparison']} | {c['dataset']} | {c['mean']:+.3f} | [{c['low']:+.3f}, {c['high']:+.3f}] | "
              f"{c['verdict']} |" for c in result["comparisons"]]
    return "\n".join(lines) + "\n"
