"""Paired bootstrap intervals over test images x training seeds (the evidence issue).

Two systems scored on the same N test images under S training seeds give two (S, N) tables of per-image
scores; a seed-free reference (the prior, a training-free cue) is one row repeated. Each bootstrap
replicate draws S seeds and N images with replacement, independently, and takes the mean of the paired
differences over the drawn (seed, image) cells, so the interval covers both the images' spread and the
run-to-run spread of training. Percentile interval; a claim "holds" only when its whole interval is past
the margin.
"""

from __future__ import annotations

from typing import Any

import numpy as np

REPLICATES = 10000
LEVEL = 0.95


def _table(scores: Any) -> np.ndarray:
    table = np.asarray(scores, dtype=np.float64)
    if table.ndim == 1:
        table = table[None]
    if table.ndim != 2 or table.shape[1] == 0 or not np.isfinite(table).all():
        raise ValueError(f"paired bootstrap: expected a finite (seeds, images) table, got shape {table.shape}")
    return table


def paired_bootstrap(a: Any, b: Any, replicates: int = REPLICATES, level: float = LEVEL,
                     seed: int = 0) -> dict[str, float]:
    """Mean and percentile interval of ``a - b`` over images x seeds.

    Args:
        a, b: (S, N) per-image scores (or (N,) for a seed-free system, repeated over the seeds); the images
            in the same order in both, the seeds paired by index.
        replicates: bootstrap replicates; level: interval coverage; seed: the resampling's seed.

    Returns:
        ``{"mean", "low", "high", "seeds", "images"}`` (``mean``: the observed mean difference).
    """
    a, b = _table(a), _table(b)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"paired bootstrap: the two systems were scored on {a.shape[1]} and {b.shape[1]} images")
    seeds = max(a.shape[0], b.shape[0])
    if a.shape[0] not in (1, seeds) or b.shape[0] not in (1, seeds):
        raise ValueError(f"paired bootstrap: {a.shape[0]} and {b.shape[0]} seeds do not pair")
    diff = np.broadcast_to(a, (seeds, a.shape[1])) - np.broadcast_to(b, (seeds, b.shape[1]))
    rng = np.random.default_rng(seed)
    s = rng.integers(0, seeds, (replicates, seeds))
    i = rng.integers(0, diff.shape[1], (replicates, diff.shape[1]))
    means = diff[s[:, :, None], i[:, None, :]].mean(axis=(1, 2))
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return {"mean": float(diff.mean()), "low": float(low), "high": float(high), "seeds": int(seeds),
            "images": int(diff.shape[1])}


def verdict(interval: dict[str, float], margin: float = 0.0) -> str:
    """``holds`` (the interval lies above ``margin``), ``does not hold`` (below it) or ``not established``."""
    if interval["low"] > margin:
        return "holds"
    if interval["high"] < margin:
        return "does not hold"
    return "not established"
