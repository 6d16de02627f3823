"""Segmentation metrics of the navigable class: count, then reduce (model-spec section 5).

Counts are int64 arrays whose last axis is ``COUNT_NAMES`` = (tp, fp, fn, tn), taken over the valid
pixels (label != ``IGNORE``) of one image at the label's original resolution. Metrics are computed
from counts, and every reduction over a split is named:

- ``per_image``: each metric computed per image, then mean and standard deviation over the images
  (the paper's "mIoU 0.762 +- 0.038"). The standard deviation is the population one (ddof = 0).
  A metric whose denominator is 0 on an image (e.g. precision with no predicted navigable pixel) is
  undefined there and left out of that metric's mean (``n`` says how many images entered).
- ``pooled``: counts summed over the split, then one metric (how SNE-RoadSeg and ORFD report).

KITTI road benchmark scores (the official devkit ``evaluateRoad``): the confidence map quantised to
8 bits as the devkit reads it from a PNG (``round(255 p)``), 256 thresholds ``k / 255``, a pixel is
positive at threshold k when its quantised value ``q >= k``; FN / FP per threshold are accumulated
over the split, then precision / recall curves, MaxF, and the 11-point interpolated average precision
(recall levels ``numpy.arange(0, 1.1, 0.1)``, as the devkit).

One decision rule (:func:`navigable`): a pixel is navigable when its probability is strictly above
0.5 (equivalently: the navigable logit strictly above the other); an exact tie is not navigable, as
in the published SNE-RoadSeg (``pred > 0.5``). Training monitors, evaluation, prediction and the
planner all call it.

Collapse (:func:`collapse_reason`): a run whose test predictions are (near) constant is reported as
collapsed, never as a data point.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from psvdata.labels import IGNORE, NAVIGABLE

COUNT_NAMES = ("tp", "fp", "fn", "tn")
METRIC_NAMES = ("iou", "accuracy", "precision", "recall", "f")
N_THRESHOLDS = 256
Reduction = Literal["per_image", "pooled"]
DECISION_THRESHOLD = 0.5
COLLAPSE_SHARE = 0.02  # predicted-positive share of valid pixels outside [2 %, 98 %] = (near) constant


def navigable(prob, threshold: float = DECISION_THRESHOLD):
    """The one decision rule: ``prob > threshold`` (ties are not navigable).

    Args:
        prob: navigable probability, a numpy array or a torch tensor of any shape.
        threshold: decision threshold (0.5; the KITTI curves sweep their own thresholds).

    Returns:
        Bool array / tensor of the same shape.
    """
    return prob > threshold


def collapse_reason(counts: np.ndarray) -> str | None:
    """Why a split's predictions count as collapsed, or None when they do not.

    Collapsed (from the counts summed over the split): the predicted-positive share of the valid
    pixels is below ``COLLAPSE_SHARE`` or above ``1 - COLLAPSE_SHARE``, or the recall is below
    ``COLLAPSE_SHARE`` (almost nothing navigable found), or the specificity is below
    ``COLLAPSE_SHARE`` (almost every non-navigable pixel called navigable).

    Args:
        counts: (N, 4) or (4,) counts (tp, fp, fn, tn).
    """
    tp, fp, fn, tn = (float(v) for v in np.asarray(counts, np.int64).reshape(-1, 4).sum(axis=0))
    valid = tp + fp + fn + tn
    if valid == 0:
        return None
    share = (tp + fp) / valid
    if share < COLLAPSE_SHARE:
        return f"predicts navigable on {100 * share:.1f} % of the valid pixels (almost nothing)"
    if share > 1 - COLLAPSE_SHARE:
        return f"predicts navigable on {100 * share:.1f} % of the valid pixels (almost everything)"
    if tp + fn > 0 and tp / (tp + fn) < COLLAPSE_SHARE:
        return f"recall {tp / (tp + fn):.3f}: almost no navigable pixel found"
    if fp + tn > 0 and tn / (fp + tn) < COLLAPSE_SHARE:
        return f"specificity {tn / (fp + tn):.3f}: almost every non-navigable pixel called navigable"
    return None


def _check_same_shape(pred: np.ndarray, label: np.ndarray, what: str) -> None:
    if pred.ndim != 2 or pred.shape != label.shape:
        raise ValueError(f"{what}: prediction of shape {tuple(pred.shape)} and label of shape "
                         f"{tuple(label.shape)} differ; expected both (H, W) at the label's original "
                         "resolution (upsample the prediction first, see psvnet.resample.to_label_size)")


def confusion_counts(pred: np.ndarray, label: np.ndarray) -> np.ndarray:
    """Confusion counts of the navigable class over the valid pixels of one image.

    Args:
        pred: (H, W) bool (or 0/1) hard prediction, True = navigable.
        label: (H, W) uint8 label, 1 navigable / 0 not / 255 ignore.

    Returns:
        (4,) int64 counts (tp, fp, fn, tn).

    Raises:
        ValueError: shapes differ (the message names both).
    """
    pred = np.asarray(pred)
    label = np.asarray(label)
    _check_same_shape(pred, label, "confusion_counts")
    valid = label != IGNORE
    p = pred.astype(bool) & valid
    g = label == NAVIGABLE
    tp = np.count_nonzero(p & g)
    fp = np.count_nonzero(p) - tp
    fn = np.count_nonzero(g) - tp
    tn = np.count_nonzero(valid) - tp - fp - fn
    return np.array([tp, fp, fn, tn], dtype=np.int64)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    num = np.asarray(num, dtype=np.float64)
    den = np.asarray(den, dtype=np.float64)
    out = np.full(np.broadcast(num, den).shape, np.nan)
    np.divide(num, den, out=out, where=den > 0)
    return out


def metrics_from_counts(counts: np.ndarray) -> dict[str, np.ndarray]:
    """IoU, accuracy, precision, recall and F from counts.

    Args:
        counts: (..., 4) counts (tp, fp, fn, tn).

    Returns:
        ``METRIC_NAMES`` -> (...) float64 arrays; NaN where a denominator is 0.
        IoU = TP/(TP+FP+FN), accuracy = (TP+TN)/all, precision = TP/(TP+FP), recall = TP/(TP+FN),
        F = 2TP/(2TP+FP+FN).
    """
    counts = np.asarray(counts, dtype=np.int64)
    if counts.shape[-1:] != (4,):
        raise ValueError(f"metrics_from_counts: expected counts of shape (..., 4), got {counts.shape}")
    tp, fp, fn, tn = np.moveaxis(counts, -1, 0)
    return {
        "iou": _ratio(tp, tp + fp + fn),
        "accuracy": _ratio(tp + tn, tp + fp + fn + tn),
        "precision": _ratio(tp, tp + fp),
        "recall": _ratio(tp, tp + fn),
        "f": _ratio(2 * tp, 2 * tp + fp + fn),
    }


def _number(x: float) -> float | None:
    return None if not np.isfinite(x) else float(x)


def reduce_counts(counts: np.ndarray, reduction: Reduction) -> dict:
    """Reduce per-image counts over a split.

    Args:
        counts: (N, 4) per-image counts.
        reduction: ``per_image`` -> ``{metric: {"mean", "std", "n"}}`` (undefined images left out);
            ``pooled`` -> ``{metric: value}`` from the summed counts. Undefined values are None.
    """
    counts = np.asarray(counts, dtype=np.int64).reshape(-1, 4)
    if reduction == "pooled":
        return {k: _number(v) for k, v in metrics_from_counts(counts.sum(axis=0)).items()}
    if reduction == "per_image":
        out = {}
        for name, values in metrics_from_counts(counts).items():
            defined = values[np.isfinite(values)]
            out[name] = {
                "mean": _number(defined.mean()) if defined.size else None,
                "std": _number(defined.std()) if defined.size else None,
                "n": int(defined.size),
            }
        return out
    raise ValueError(f"reduction must be 'per_image' or 'pooled', got {reduction!r}")


def quantise(prob: np.ndarray) -> np.ndarray:
    """(H, W) probability in [0, 1] -> (H, W) uint8 ``round(255 p)`` (how it is saved as a PNG)."""
    scaled = np.clip(np.asarray(prob, dtype=np.float32), 0.0, 1.0)
    scaled *= 255.0
    return np.rint(scaled, out=scaled).astype(np.uint8)


def threshold_counts(prob: np.ndarray, label: np.ndarray) -> np.ndarray:
    """Per-threshold counts for the KITTI benchmark curves, for one image.

    Args:
        prob: (H, W) navigable confidence in [0, 1] (float), or already quantised uint8 (0..255).
        label: (H, W) uint8 label 1 / 0 / 255 (ignored pixels are not counted).

    Returns:
        (256, 4) int64 counts (tp, fp, fn, tn) at thresholds k / 255, k = 0..255, a pixel being
        positive when its quantised confidence q >= k (as the devkit's histogram with bins
        [-inf, t_0, ..., t_255, inf]).
    """
    prob = np.asarray(prob)
    label = np.asarray(label)
    _check_same_shape(prob, label, "threshold_counts")
    q = prob if prob.dtype == np.uint8 else quantise(prob)
    # one histogram over (class, q): offset 0 negatives, 256 positives, 512 ignored
    offset = np.zeros(256, np.intp)
    offset[NAVIGABLE], offset[IGNORE] = N_THRESHOLDS, 2 * N_THRESHOLDS
    hist = np.bincount((offset[label] + q).ravel(), minlength=3 * N_THRESHOLDS)
    neg_hist, pos_hist = hist[:N_THRESHOLDS], hist[N_THRESHOLDS: 2 * N_THRESHOLDS]
    # number of pixels with q >= k, for k = 0..255: reversed cumulative sum
    tp = np.cumsum(pos_hist[::-1])[::-1]
    fp = np.cumsum(neg_hist[::-1])[::-1]
    n_pos, n_neg = int(pos_hist.sum()), int(neg_hist.sum())
    return np.stack([tp, fp, n_pos - tp, n_neg - fp], axis=1).astype(np.int64)


def kitti_scores(curve_counts: np.ndarray) -> dict:
    """MaxF and 11-point AP from per-threshold counts accumulated over a split (devkit ``evaluateRoad``).

    Args:
        curve_counts: (256, 4) counts (tp, fp, fn, tn) per threshold, summed over the images.

    Returns:
        ``maxF``, ``AP``, and at the MaxF operating point ``precision``, ``recall``, ``threshold``
        (in [0, 1]); ``curve``: dict of (256,) ``threshold``, ``precision``, ``recall`` arrays for the
        P/R curve (before the devkit drops the points with precision = recall = 0). Scores are None
        when the split has no positive pixel.
    """
    counts = np.asarray(curve_counts, dtype=np.int64)
    if counts.shape != (N_THRESHOLDS, 4):
        raise ValueError(f"kitti_scores: expected counts of shape ({N_THRESHOLDS}, 4), got {counts.shape}")
    tp, fp, fn, _ = counts.T.astype(np.float64)
    thresholds = np.arange(N_THRESHOLDS) / (N_THRESHOLDS - 1.0)
    n_pos = tp[0] + fn[0]
    curve = {"threshold": thresholds, "precision": tp / (tp + fp + 1e-10),
             "recall": tp / n_pos if n_pos > 0 else np.zeros_like(tp)}
    if n_pos == 0:
        return {"maxF": None, "AP": None, "precision": None, "recall": None, "threshold": None, "curve": curve}
    recall, precision = curve["recall"], curve["precision"]
    keep = ~((recall == 0) & (precision == 0))
    recall, precision, kept_thresholds = recall[keep], precision[keep], thresholds[keep]
    if recall.size == 0:
        return {"maxF": 0.0, "AP": 0.0, "precision": 0.0, "recall": 0.0, "threshold": None, "curve": curve}
    ap = 0.0
    levels = np.arange(0, 1.1, 0.1)
    for level in levels:
        reached = recall >= level
        ap += float(precision[reached].max()) if reached.any() else 0.0
    ap /= len(levels)
    f = 2.0 * precision * recall / (precision + recall + 1e-10)
    best = int(f.argmax())
    return {"maxF": float(f[best]), "AP": ap, "precision": float(precision[best]),
            "recall": float(recall[best]), "threshold": float(kept_thresholds[best]), "curve": curve}
