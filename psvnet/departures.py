"""``psvnet departures``: the effect of each departure from the paper's PSV-Net, one at a time, on validation.

Every row trains PSV-Net at 0 % labels with the profile's ``train.psv`` settings (the ``paper`` row: the
paper's method with the implementation decisions documented in :mod:`psvnet.methods.psv`) changed in one
way: an earlier decision restored to the paper's literal form, or one of the scene departures added
(``prior_mode: barrier``, ``prior_temperature``) or combined with another. Each is scored on the run's
**validation frames** (the seeded ``val_fraction`` of the labelled training frames that training holds out,
:func:`psvnet.data.validation_subset`), never on the test split; the labels this consumes are stated in the
table. Beside Net-I and Net-II the table gives the training-free references (the prior's 0.5 region, the
``geometric`` and ``barrier`` cues, Net-II's ``init``ial polyline) and, per row, the mean pairwise IoU
between Net-II masks of different frames (:mod:`psvnet.diagnose`). Rows are means over ``seeds`` (the
training seed; the label seed, hence the validation frames, stays fixed).

Outputs: ``out`` (JSON: rows with per-seed values and the per-stage diagnostics of each run) and ``out`` with
suffix ``.md`` (the table the README quotes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from psvdata.errors import ConfigError
from psvdata.io import read_json, write_json, write_text
from psvnet.evaluate import EvaluateConfig, evaluate
from psvnet.train import train
from psvnet.train_config import load_train_config

PAPER = "paper (the profile's train.psv)"
DEPARTURES: dict[str, dict[str, Any]] = {
    PAPER: {},
    "no prior log-odds in Net-I's logits (paper: plain U-Net logits)": {"prior_offset": False},
    "KL summed over the pixels beside a per-pixel reconstruction (the spec's literal loss)": {"kl_per_pixel": False},
    "sigma 0.5 instead of 0.3": {"sigma": 0.5},
    "decoder kernel 3 instead of 1": {"decoder_kernel": 3},
    "likelihood over every pixel, missing-depth normals included": {"masked_likelihood": False},
    "Net-II input RGB (paper: the image) instead of normals": {"net2_input": "rgb"},
    "Net-II trained against the pseudo label itself (paper) instead of its column runs": {"net2_target": "pseudo"},
    "non-navigable class a mixture of 2 decoder colours": {"nonnav_components": 2},
    "scene: prior temperature 2 (the fixed prior flattened)": {"prior_temperature": 2.0},
    "scene: barrier prior (per-frame prior from the flat region reached from the bottom)": {"prior_mode": "barrier"},
    "scene: barrier prior, weight 0.5 instead of 0.8": {"prior_mode": "barrier", "barrier_weight": 0.5},
    "scene: barrier prior + Net-II input normals and RGB": {"prior_mode": "barrier", "net2_input": "both"},
    "scene: barrier prior + Net-II starts from the frame's barrier outline": {"prior_mode": "barrier",
                                                                              "net2_init": "barrier"},
    "scene: barrier prior + Net-II's target bridges column gaps of up to 4 rows": {"prior_mode": "barrier",
                                                                                   "target_gap": 4},
    "scene: barrier prior + barrier start + gaps of 4 rows bridged": {"prior_mode": "barrier", "net2_init": "barrier",
                                                                      "target_gap": 4},
    "scene: Net-II's learned column start (fixed prior)": {"net2_init": "columns"},
    "scene: barrier prior + Net-II's learned column start": {"prior_mode": "barrier", "net2_init": "columns"},
    "scene: barrier prior + Net-II's learning rate decayed linearly over the run": {"prior_mode": "barrier",
                                                                                  "net2_schedule": "linear"},
    "scene: barrier prior + Net-II also sees the frame's barrier region": {"prior_mode": "barrier",
                                                                          "net2_barrier": True},
    "scene: barrier prior + Net-II sees the barrier region and starts from its outline": {
        "prior_mode": "barrier", "net2_barrier": True, "net2_init": "barrier"},
    "scene: barrier prior + Net-II sees the barrier region, its rate decayed linearly": {
        "prior_mode": "barrier", "net2_barrier": True, "net2_schedule": "linear"},
    "scene: barrier prior + E2 sees the region + a colour change bounds it (chromaticity 0.03)": {
        "prior_mode": "barrier", "net2_barrier": True, "barrier_colour": 0.03},
    "scene: barrier prior + E2 sees the region + colour 0.03, no prior floor": {
        "prior_mode": "barrier", "net2_barrier": True, "barrier_colour": 0.03, "barrier_floor": 0.0},
    "scene: barrier prior + E2 sees the region + colour 0.02, no prior floor": {
        "prior_mode": "barrier", "net2_barrier": True, "barrier_colour": 0.02, "barrier_floor": 0.0},
    "scene: barrier prior + E2 sees the region + colour 0.05, no prior floor": {
        "prior_mode": "barrier", "net2_barrier": True, "barrier_colour": 0.05, "barrier_floor": 0.0},
}
REFERENCES = ("prior", "geometric", "barrier", "init")  # training-free heads, scored once (seed 0's run)
# The domain-adaptation check on validation (``transfer``: the target's prepared folder): a KITTI run's Net-II
# scored on ORFD's labelled training and validation frames (never its test split), brought to the input size
# as the cross-evaluation does.
TRANSFER = {"kitti": {"dataset": "orfd", "split": "train,val", "fit": "bottom_crop"}}


def _miou(metrics: dict[str, Any]) -> float:
    return float(metrics["per_image"]["iou"]["mean"])


def _diagnostic(metrics: dict[str, Any], key: str) -> Any:
    return (metrics.get("diagnostics") or {}).get(key)


def _mean(values: list[float | None]) -> float | None:
    return None if any(v is None for v in values) else float(np.mean(values))


def run_departures(params_path: str | Path | None, dataset: str, out: str | Path, runs: str | Path,
                   seeds: tuple[int, ...] = (0,), only: tuple[str, ...] = (),
                   transfer: str | Path | None = None) -> dict[str, Any]:
    """Train and score every departure (or those whose name contains one of ``only``); write ``out``.

    With ``only``, the rows of the other departures (and the references) are kept from an existing ``out``
    of the same dataset and seeds, so one new row can be added without retraining the table.

    Returns:
        ``{"dataset", "seeds", "split", "val_frames", "labels_consumed", "references": {head: {"miou",
        "pairwise_iou"}}, "gt_pairwise_iou", "rows": [{"departure", "override", "net1", "net2", "net1_gain",
        "net2_gain", "net1_obstacles_navigable", "net2_pairwise_iou", "stages", "per_seed": [...]}]}`` (mIoU on
        the validation frames; gains over the prior's; ``stages``: seed-mean per-stage IoU and pairwise IoU).
    """
    out, runs = Path(out), Path(runs)
    if transfer is not None and dataset not in TRANSFER:
        raise ConfigError(f"departures: a transfer check exists for {', '.join(TRANSFER)} only, not {dataset!r}")
    target = None if transfer is None else {**TRANSFER[dataset], "prepared": Path(transfer)}
    kept: dict[str, dict[str, Any]] = {}
    references: dict[str, dict[str, float | None]] = {}
    val_frames: list[str] = []
    gt_pairwise = None
    if only and out.is_file():
        earlier = read_json(out)
        if earlier.get("dataset") == dataset and earlier.get("seeds") == list(seeds):
            kept = {r["departure"]: r for r in earlier["rows"] if not any(o in r["departure"] for o in only)}
            references, val_frames = earlier["references"], list(earlier["val_frames"])
            gt_pairwise = earlier.get("gt_pairwise_iou")
    rows: list[dict[str, Any]] = []
    for index, (name, override) in enumerate(DEPARTURES.items()):
        if name in kept:
            rows.append(kept[name])
            continue
        if only and not any(o in name for o in only):
            continue
        per_seed = []
        for seed in seeds:
            run = runs / f"{index}" / f"seed{seed}"
            config = load_train_config(params_path, {"dataset": dataset, "method": "psv", "labels": 0.0,
                                                     "seed": seed, "out": str(run)}, override)
            train(config)
            val_frames = list(read_json(run / "config.json")["val_frames"])
            heads = ("net1", "net2") + (REFERENCES if not references else ())
            scores: dict[str, Any] = {"seed": seed}
            for head in heads:
                metrics = evaluate(run / "model.pt", config.prepared, dataset, run / f"eval_{head}.json",
                                   EvaluateConfig(split=config.split, frames=tuple(val_frames), head=head,
                                                  kitti_bev=False, examples=0))
                if head in REFERENCES:
                    references[head] = {"miou": _miou(metrics),
                                        "pairwise_iou": _diagnostic(metrics, "pairwise_iou_pred")}
                    continue
                scores[head] = _miou(metrics)
                if head == "net1":
                    scores["net1_obstacles_navigable"] = _diagnostic(metrics, "obstacles_in_prior_navigable")
                else:
                    scores["net2_pairwise_iou"] = _diagnostic(metrics, "pairwise_iou_pred")
                    scores["stages"] = _diagnostic(metrics, "stages")
                    gt_pairwise = _diagnostic(metrics, "pairwise_iou_gt")
            if target is not None:
                scores.update(_transfer_scores(run, target))
            per_seed.append(scores)
        prior = references["prior"]["miou"]
        net1 = float(np.mean([s["net1"] for s in per_seed]))
        net2 = float(np.mean([s["net2"] for s in per_seed]))
        stages = {stage: {key: _mean([s["stages"][stage][key] for s in per_seed]) for key in ("iou", "pairwise_iou")}
                  for stage in per_seed[0]["stages"]}
        rows.append({"departure": name, "override": override, "net1": net1, "net2": net2,
                     "net1_gain": net1 - prior, "net2_gain": net2 - prior,
                     "net1_obstacles_navigable": _mean([s["net1_obstacles_navigable"] for s in per_seed]),
                     "net2_pairwise_iou": _mean([s["net2_pairwise_iou"] for s in per_seed]),
                     "transfer": _mean([s.get("transfer") for s in per_seed]),
                     "transfer_pairwise_iou": _mean([s.get("transfer_pairwise_iou") for s in per_seed]),
                     "stages": stages, "per_seed": per_seed})
    result = {"dataset": dataset, "seeds": list(seeds), "split": "validation", "val_frames": val_frames,
              "labels_consumed": len(val_frames), "references": references, "prior_miou": references["prior"]["miou"],
              "gt_pairwise_iou": gt_pairwise, "rows": rows}
    write_json(out, result)
    write_text(out.with_suffix(".md"), departures_markdown(result))
    return result


def _transfer_scores(run: Path, target: dict[str, Any]) -> dict[str, Any]:
    """Net-II of ``run`` on the ``target`` of :data:`TRANSFER`: mIoU, pairwise IoU and the GT's pairwise IoU."""
    metrics = evaluate(run / "model.pt", target["prepared"], target["dataset"], run / "eval_transfer.json",
                       EvaluateConfig(split=target["split"], fit=target["fit"], head="net2", kitti_bev=False,
                                      examples=0))
    return {"transfer": _miou(metrics), "transfer_pairwise_iou": _diagnostic(metrics, "pairwise_iou_pred"),
            "transfer_gt_pairwise_iou": _diagnostic(metrics, "pairwise_iou_gt"),
            "transfer_frames": int(metrics["n_images"])}


def _cell(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def departures_markdown(result: dict[str, Any]) -> str:
    """The tables of :func:`run_departures` as Markdown: the rows (mIoU, gain over the prior, pairwise
    IoU), the training-free references, and the per-stage diagnostics of the paper and the best row."""
    refs = result["references"]
    lines = [f"PSV-Net, 0 % labels, {result['dataset']}: the {result['labels_consumed']} validation frames "
             f"(labels consumed by these choices: {result['labels_consumed']}, beside the prior's 10), mean over "
             f"seeds {result['seeds']}. Obstacles: share of the obstacle pixels inside the prior's 0.5 region that "
             "Net-I calls navigable; pairwise: mean IoU between Net-II's masks of different frames (the GT masks': "
             f"{_cell(result.get('gt_pairwise_iou'))}).", "",
             "| training-free reference | mIoU | pairwise |", "|---|---|---|"]
    lines += [f"| {head} | {_cell(v['miou'])} | {_cell(v['pairwise_iou'])} |" for head, v in refs.items()]
    gt = next((s.get("transfer_gt_pairwise_iou") for r in result["rows"] for s in r["per_seed"]
               if s.get("transfer_gt_pairwise_iou") is not None), None)
    target = TRANSFER.get(result["dataset"]) if gt is not None else None
    transfer = ""
    if target:
        lines += ["", f"{result['dataset']} -> {target['dataset']}: Net-II on {target['dataset']}'s {target['split']} "
                  f"frames (labels consumed: those frames; never its test split; fit {target['fit']}; the GT masks' "
                  f"pairwise IoU {_cell(gt)}); n/a: a row trained before this column existed."]
        transfer = f" {result['dataset']} -> {target['dataset']} mIoU | pairwise |"
    lines += ["", "| setting | Net-I mIoU | Net-I - prior | Net-II mIoU | Net-II - prior | Net-I obstacles | "
              "Net-II pairwise |" + transfer, "|---|---|---|---|---|---|---|" + ("---|---|" if target else "")]
    lines += [f"| {r['departure']} | {r['net1']:.3f} | {r['net1_gain']:+.3f} | {r['net2']:.3f} | "
              f"{r['net2_gain']:+.3f} | {_cell(r.get('net1_obstacles_navigable'))} | "
              f"{_cell(r.get('net2_pairwise_iou'))} |"
              + (f" {_cell(r.get('transfer'))} | {_cell(r.get('transfer_pairwise_iou'))} |" if target else "")
              for r in result["rows"]]
    shown = [r for r in result["rows"] if r["departure"] == PAPER]
    best = max(result["rows"], key=lambda r: r["net2"])
    shown += [best] if best not in shown else []
    for row in shown:
        lines += ["", f"Where the scene's signal goes, stage by stage ({row['departure']}): mean IoU with the GT "
                  "and pairwise IoU across frames, at the input size.", "", "| stage | IoU | pairwise |",
                  "|---|---|---|"]
        lines += [f"| {stage} | {_cell(v['iou'])} | {_cell(v['pairwise_iou'])} |" for stage, v in row["stages"].items()]
    return "\n".join(lines) + "\n"
