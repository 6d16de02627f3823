"""``psvnet tune``: one tuning protocol for every method, on validation.

Each method starts from its published learning rates (:data:`START`: model-spec section 4 for the baselines,
the paper's Adam 1e-3 / 1e-4 for PSV-Net) and gets the same tries: every rate of the method multiplied by each
of :data:`FACTORS`, trained at one reference label fraction (:data:`REFERENCE_LABELS`, the same for every
method and dataset) with the profile's budget and everything else of its ``train.<method>`` section. A try is
scored by the mean per-image IoU of the checkpoint the run keeps (:func:`psvnet.train_config.checkpoint_rule`)
on the run's **validation frames** (the seeded ``val_fraction`` of the labelled training frames that training
holds out, :func:`psvnet.data.validation_subset`); the test split is never opened. The best factor is chosen
(exact ties: the one nearest the published rate) and committed once, as the method's rates in
``datasets.<dataset>.<method>`` of ``params.yaml``; it is not searched again on each run.

PSV-Net's D1 decoder (9 weights) keeps its rate at 10 x Net-I's (``decoder_lr``), an implementation decision of
this project, scaled with the others. ``psvx`` (PSV-Net, ours) is tuned on its own, like any other method.

Outputs: ``out`` (JSON: every try, its rates, validation mIoU and convergence, the choice per method and the
labels the choice consumed) and ``out`` with suffix ``.md`` (the table the README quotes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from psvdata.errors import ConfigError
from psvdata.io import read_json, write_json, write_text
from psvnet.evaluate import EvaluateConfig, evaluate
from psvnet.train import train
from psvnet.train_config import load_train_config

FACTORS = (1 / 3, 1.0, 3.0)
REFERENCE_LABELS = 0.3
PSV_START = {"lr1": 1e-3, "decoder_lr": 1e-2, "lr2": 1e-4}  # the paper: Adam 1e-3 (Net-I) / 1e-4 (Net-II)
START: dict[str, dict[str, float]] = {
    "psv": PSV_START,
    "psvx": PSV_START,
    "sne": {"lr": 1e-3},  # SNE-RoadSeg: SGD 1e-3 (model-spec section 4)
    "off": {"lr": 1e-3},  # OFF-Net: SGD 1e-3
}


def rates(method: str, factor: float) -> dict[str, float]:
    """The learning rates of ``method`` at ``factor`` x its published start (rounded to 4 significant digits)."""
    if method not in START:
        raise ConfigError(f"tune: no published learning rate for method {method!r}; known: {sorted(START)}")
    return {key: float(f"{value * factor:.4g}") for key, value in START[method].items()}


def labels_read(resolved: dict[str, Any], prior: str | None) -> dict[str, int]:
    """The labelled frames a reference run's choice reads (``resolved``: its ``config.json``): ``training`` (its
    labelled subset), ``validation``, ``prior`` (the frames behind the Net-I prior when the method has one: its
    ``.json`` beside the ``.npy``, else 0) and ``distinct`` (the three together, each frame once)."""
    sidecar = Path(prior).with_suffix(".json") if prior else None
    prior_frames = (list(read_json(sidecar).get("frames") or []) if resolved["method"].startswith("psv")
                    and sidecar is not None and sidecar.is_file() else [])
    frames = [*resolved["labelled_frames"], *resolved["val_frames"], *prior_frames]
    return {"training": len(resolved["labelled_frames"]), "validation": len(resolved["val_frames"]),
            "prior": len(prior_frames), "distinct": len(set(frames))}


def choose(tries: list[dict[str, Any]]) -> dict[str, Any]:
    """The try of the best validation mIoU; exact ties go to the factor nearest 1 (the published rate)."""
    return max(tries, key=lambda t: (t["val_miou"], -abs(t["factor"] - 1.0)))


def run_tuning(params_path: str | Path | None, dataset: str, methods: tuple[str, ...], out: str | Path,
               runs: str | Path, seed: int = 0) -> dict[str, Any]:
    """Train every method at every factor at :data:`REFERENCE_LABELS` on ``dataset``, score on validation, write
    ``out``. Returns ``{"dataset", "reference_labels", "factors", "seed", "split": "validation", "val_frames",
    "labels_consumed": {method: :func:`labels_read`}, "tries": [{"method", "factor", "rates", "val_miou",
    "converged", "selected_step"}], "chosen": {method: {"factor", "rates", "val_miou"}}}``."""
    out, runs = Path(out), Path(runs)
    tries: list[dict[str, Any]] = []
    val_frames: list[str] = []
    consumed: dict[str, dict[str, int]] = {}
    for method in methods:
        for factor in FACTORS:
            run = runs / method / f"x{factor:.3g}"
            overrides = {"dataset": dataset, "method": method, "labels": REFERENCE_LABELS, "seed": seed,
                         "out": str(run)}
            config = load_train_config(params_path, overrides, rates(method, factor))
            train(config)
            resolved = read_json(run / "config.json")
            val_frames = list(resolved["val_frames"])
            consumed[method] = labels_read(resolved, config.prior)
            if not val_frames:
                raise ConfigError(f"tune: {run / 'config.json'} has no validation frames; raise train.common."
                                  "val_fraction (the tuning scores on validation only)")
            metrics = evaluate(run / "model.pt", config.prepared, dataset, run / "eval_val.json",
                               EvaluateConfig(split=config.split, frames=tuple(val_frames), kitti_bev=False,
                                              examples=0, diagnose=False))
            summary = metrics.get("training") or {}
            tries.append({"method": method, "factor": factor, "rates": rates(method, factor),
                          "val_miou": float(metrics["per_image"]["iou"]["mean"]),
                          "converged": summary.get("converged"), "selected_step": summary.get("selected_step")})
    chosen = {}
    for method in methods:
        best = choose([t for t in tries if t["method"] == method])
        chosen[method] = {"factor": best["factor"], "rates": best["rates"], "val_miou": best["val_miou"]}
    result = {"dataset": dataset, "reference_labels": REFERENCE_LABELS, "factors": list(FACTORS), "seed": seed,
              "split": "validation", "val_frames": val_frames,
              "labels_consumed": consumed,
              "tries": tries, "chosen": chosen}
    write_json(out, result)
    write_text(out.with_suffix(".md"), tuning_markdown(result))
    return result


def tuning_markdown(result: dict[str, Any]) -> str:
    """The tries of :func:`run_tuning` and the choice per method, as Markdown."""
    labels = next(iter(result["labels_consumed"].values()))
    prior = labels["prior"] or max(v["prior"] for v in result["labels_consumed"].values())
    lines = [f"Learning rates, {result['dataset']}: each method's published rates x {{1/3, 1, 3}}, trained at "
             f"{result['reference_labels']:.0%} labels (seed {result['seed']}), scored on the "
             f"{labels['validation']} validation frames (labels consumed: those, beside the "
             f"{labels['training']} labelled training frames of the reference runs and, for PSV-Net, the prior's "
             f"{prior}). Chosen: the best validation mIoU.", "",
             "| method | factor | rates | validation mIoU | converged | chosen |", "|---|---|---|---|---|---|"]
    for t in result["tries"]:
        rate = ", ".join(f"{k} {v:g}" for k, v in t["rates"].items())
        mark = "yes" if result["chosen"][t["method"]]["factor"] == t["factor"] else ""
        lines.append(f"| {t['method']} | {t['factor']:.3g} | {rate} | {t['val_miou']:.3f} | {t['converged']} | "
                     f"{mark} |")
    return "\n".join(lines) + "\n"
