"""``psvnet departures``: the effect of each of our departures from the paper's PSV-Net, one at a time.

Every row trains PSV-Net at 0 % labels with the profile's settings (``params.yaml``) except one
departure restored to the paper's literal form (or to the alternative the paper leaves open, or a
measured alternative of ours that was not adopted), and
scores Net-I (the pseudo label) and Net-II (E2, the default head) on the test split, beside the
prior alone (the Net-I prior thresholded by :func:`psvnet.metrics.navigable`). The gain over the
prior is what the self-supervision adds. Rows are means over ``seeds``.

Outputs: ``out`` (JSON: rows with per-seed values) and ``out`` with suffix ``.md`` (the table the
README quotes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from psvdata.io import write_json, write_text
from psvnet.evaluate import EvaluateConfig, evaluate
from psvnet.train import train
from psvnet.train_config import load_train_config

DEPARTURES: dict[str, dict[str, Any]] = {
    "ours (the profile's settings)": {},
    "no prior log-odds in Net-I's logits (paper: plain U-Net logits)": {"prior_offset": False},
    "KL summed over the pixels beside a per-pixel reconstruction (the spec's literal loss)": {"kl_per_pixel": False},
    "sigma 0.5 (our earlier choice) instead of 0.3": {"sigma": 0.5},
    "decoder kernel 3 instead of 1": {"decoder_kernel": 3},
    "likelihood over every pixel, missing-depth normals included": {"masked_likelihood": False},
    "Net-II input RGB (paper: the image) instead of normals": {"net2_input": "rgb"},
    "Net-II trained against the pseudo label itself (paper) instead of its column runs": {"net2_target": "pseudo"},
    "non-navigable class a mixture of 2 decoder colours (not adopted; paper: one colour)": {"nonnav_components": 2},
}


def _miou(metrics: dict[str, Any]) -> float:
    return float(metrics["per_image"]["iou"]["mean"])


def _diagnostic(metrics: dict[str, Any], key: str) -> float | None:
    value = (metrics.get("diagnostics") or {}).get(key)
    return None if value is None else float(value)


def _mean(values: list[float | None]) -> float | None:
    return None if any(v is None for v in values) else float(np.mean(values))


def run_departures(params_path: str | Path | None, dataset: str, out: str | Path, runs: str | Path,
                   seeds: tuple[int, ...] = (0,), only: tuple[str, ...] = ()) -> dict[str, Any]:
    """Train and score every departure (or those whose name contains one of ``only``); write ``out``.

    Returns:
        ``{"dataset", "seeds", "prior_miou", "gt_pairwise_iou", "rows": [{"departure", "override", "net1",
        "net2", "net1_gain", "net2_gain", "net1_obstacles_navigable", "net2_pairwise_iou", "per_seed":
        [...]}]}`` (mIoU on the test split; the two diagnostics of :mod:`psvnet.diagnose`: the share of
        obstacle pixels inside the prior's region Net-I calls navigable, the mean IoU between Net-II's
        masks of different test frames, beside the GT masks' ``gt_pairwise_iou``).
    """
    out, runs = Path(out), Path(runs)
    rows, prior, gt_pairwise = [], None, None
    for name, override in DEPARTURES.items():
        if only and not any(o in name for o in only):
            continue
        per_seed = []
        for seed in seeds:
            run = runs / f"{len(rows)}" / f"seed{seed}"
            config = load_train_config(params_path, {"dataset": dataset, "method": "psv", "labels": 0.0,
                                                     "seed": seed, "out": str(run)}, override)
            train(config)
            scores = {}
            for head in ("prior", "net1", "net2") if prior is None else ("net1", "net2"):
                metrics = evaluate(run / "model.pt", config.prepared, dataset, run / f"eval_{head}.json",
                                   EvaluateConfig(split="test", head=head, kitti_bev=False))
                scores[head] = _miou(metrics)
                if head == "net1":
                    scores["net1_obstacles_navigable"] = _diagnostic(metrics, "obstacles_in_prior_navigable")
                if head == "net2":
                    scores["net2_pairwise_iou"] = _diagnostic(metrics, "pairwise_iou_pred")
                    gt_pairwise = _diagnostic(metrics, "pairwise_iou_gt")
            prior = scores.pop("prior", prior)
            per_seed.append({"seed": seed, **scores})
        net1 = float(np.mean([s["net1"] for s in per_seed]))
        net2 = float(np.mean([s["net2"] for s in per_seed]))
        rows.append({"departure": name, "override": override, "net1": net1, "net2": net2,
                     "net1_gain": net1 - prior, "net2_gain": net2 - prior,
                     "net1_obstacles_navigable": _mean([s["net1_obstacles_navigable"] for s in per_seed]),
                     "net2_pairwise_iou": _mean([s["net2_pairwise_iou"] for s in per_seed]), "per_seed": per_seed})
    result = {"dataset": dataset, "seeds": list(seeds), "prior_miou": prior, "gt_pairwise_iou": gt_pairwise,
              "rows": rows}
    write_json(out, result)
    write_text(out.with_suffix(".md"), departures_markdown(result))
    return result


def departures_markdown(result: dict[str, Any]) -> str:
    """The table of :func:`run_departures` as Markdown (mIoU, gain over the prior alone)."""
    def cell(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.3f}"

    lines = [f"PSV-Net, 0 % labels, {result['dataset']} test split, mean over seeds {result['seeds']}; "
             f"the prior alone: {result['prior_miou']:.3f} mIoU. Obstacles: share of the obstacle pixels "
             "inside the prior's 0.5 region that Net-I calls navigable; pairwise: mean IoU between Net-II's "
             f"masks of different test frames (the GT masks': {cell(result.get('gt_pairwise_iou'))}).", "",
             "| setting | Net-I mIoU | Net-I - prior | Net-II mIoU | Net-II - prior | Net-I obstacles | "
             "Net-II pairwise |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['departure']} | {r['net1']:.3f} | {r['net1_gain']:+.3f} | {r['net2']:.3f} | "
              f"{r['net2_gain']:+.3f} | {cell(r.get('net1_obstacles_navigable'))} | "
              f"{cell(r.get('net2_pairwise_iou'))} |" for r in result["rows"]]
    return "\n".join(lines) + "\n"
