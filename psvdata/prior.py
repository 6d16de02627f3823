"""``psvdata prior``: the Net-I prior, a per-pixel navigability probability map.

From labels (default): ``n`` training frames of a prepared folder are drawn with a seed (one
``np.random.default_rng(seed).permutation`` of the labelled frames of the split, sorted by frame,
of which the first ``n`` are taken: the same rule as ``psvnet.data.labelled_subset``), each label is
resized (nearest) to a common size (default: the most common (H, W) of the split; ties -> the
largest), navigable pixels (1) are counted and the count is smoothed away from 0 and 1:
``prior = (count + alpha) / (n + 2 alpha)``. Decision: ignore pixels (255) count as non-navigable;
in KITTI they are the regions excluded from evaluation (mostly above the road and at the image
borders), where a prior should say "probably not navigable" rather than "unknown".

Parametric (``parametric=True``, for INDOOR and other unlabelled data): a lower-middle shape
``p(v, u) = s((t - horizon) / softness) * s((w(t) - |x - 0.5|) / softness)`` with ``t = (v + 0.5) / H``,
``x = (u + 0.5) / W``, ``s`` the logistic function and a half width growing linearly from ``top_width``
at the horizon to ``bottom_width`` at the bottom row (a floor seen in perspective); it is then
smoothed like a label prior, ``(n p + alpha) / (n + 2 alpha)``, so both kinds share one range.

Outputs: ``<out>`` float32 (H, W) ``.npy``, ``<out stem>.png`` (grey preview, 255 = 1) and
``<out stem>.json`` (frames used, n, seed, alpha, size, mode), all written atomically.
:func:`load_prior` reads one back, checked, at a network's input size (training and the planner).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from psvdata.config import to_dict
from psvdata.errors import ConfigError, DataError
from psvdata.io import write_json, write_npy, write_png
from psvdata.labels import NAVIGABLE
from psvdata.layout import INDEX_FILE, load_index, prepared_frames

DEFAULT_NAME = "prior.npy"


@dataclass(frozen=True)
class PriorConfig:
    """Prior parameters (``params.yaml`` section ``prior.<dataset>``).

    Attributes:
        n: number of labelled frames averaged (label prior) / pseudo-count of the parametric prior.
        seed: seed of the frame draw.
        alpha: additive smoothing (``(count + alpha) / (n + 2 alpha)``); > 0 keeps the prior off 0 and 1.
        size: (H, W) of the prior; None = most common frame size of the split.
        split: prepared split the frames are drawn from.
        parametric: use the parametric lower-middle shape instead of labels.
        horizon, top_width, bottom_width, softness: parametric shape (fractions of H and W).
    """

    n: int = 10
    seed: int = 0
    alpha: float = 1.0
    size: tuple[int, int] | None = None
    split: str = "train"
    parametric: bool = False
    horizon: float = 0.5
    top_width: float = 0.1
    bottom_width: float = 0.45
    softness: float = 0.03

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ConfigError(f"prior.n must be >= 1, got {self.n}")
        if self.alpha < 0:
            raise ConfigError(f"prior.alpha must be >= 0, got {self.alpha}")
        if self.size is not None and min(self.size) < 1:
            raise ConfigError(f"prior.size must be positive (H, W), got {self.size}")
        if not 0.0 <= self.horizon < 1.0 or self.softness <= 0:
            raise ConfigError(f"prior.horizon must be in [0, 1) and softness > 0, got {self.horizon}, {self.softness}")


@dataclass
class PriorResult:
    """The prior (H, W) float32 in (0, 1), the frames it was made from and where it was written."""

    prior: np.ndarray
    frames: list[str]
    out: Path | None


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def parametric_prior(size: tuple[int, int], config: PriorConfig = PriorConfig()) -> np.ndarray:
    """(H, W) float32 lower-middle prior of the module docstring (smoothed with ``n`` and ``alpha``)."""
    h, w = size
    t = (np.arange(h) + 0.5) / h
    x = (np.arange(w) + 0.5) / w
    grow = np.clip((t - config.horizon) / (1.0 - config.horizon), 0.0, 1.0)
    half = config.top_width + (config.bottom_width - config.top_width) * grow
    p = _sigmoid((t[:, None] - config.horizon) / config.softness) * _sigmoid(
        (half[:, None] - np.abs(x[None, :] - 0.5)) / config.softness)
    return ((config.n * p + config.alpha) / (config.n + 2 * config.alpha)).astype(np.float32)


def _common_size(sizes: list[tuple[int, int]]) -> tuple[int, int]:
    counts = Counter(sizes)
    return max(counts, key=lambda s: (counts[s], s))


def label_prior(prepared: str | Path, config: PriorConfig = PriorConfig()) -> tuple[np.ndarray, list[str]]:
    """(H, W) float32 label prior and the frames used (see the module docstring)."""
    index = load_index(prepared, config.split)
    frames = [f for f in prepared_frames(prepared, config.split) if f.has_label]
    if len(frames) < config.n:
        raise DataError(Path(prepared) / INDEX_FILE, f"at least n={config.n} labelled frames in split {config.split!r}",
                        f"{len(frames)}",
                        "lower --n or convert more frames" if frames else
                        "a split without labels (e.g. INDOOR) needs the parametric prior: psvdata prior --parametric")
    order = np.random.default_rng(config.seed).permutation(len(frames))
    chosen = [frames[i] for i in np.sort(order[: config.n])]
    size = config.size or _common_size(list(zip(index["height"].astype(int), index["width"].astype(int),
                                                strict=True)))
    count = np.zeros(size, np.float64)
    for frame in chosen:
        nav = (frame.label() == NAVIGABLE).astype(np.uint8)
        if nav.shape != tuple(size):
            nav = cv2.resize(nav, (size[1], size[0]), interpolation=cv2.INTER_NEAREST)
        count += nav
    prior = (count + config.alpha) / (config.n + 2 * config.alpha)
    return prior.astype(np.float32), [f.frame for f in chosen]


def make_prior(prepared: str | Path, config: PriorConfig = PriorConfig(), *, out: str | Path | None = None,
               dataset: str = "") -> PriorResult:
    """Compute the prior of a prepared folder and write ``.npy`` + ``.png`` + ``.json`` (default
    ``<prepared>/prior.npy``)."""
    prepared = Path(prepared)
    if config.parametric:
        size = config.size
        if size is None:
            index = load_index(prepared, config.split)
            size = _common_size(list(zip(index["height"].astype(int), index["width"].astype(int), strict=True)))
        prior, frames = parametric_prior(size, config), []
    else:
        prior, frames = label_prior(prepared, config)
    out = Path(out) if out is not None else prepared / DEFAULT_NAME
    if out.suffix != ".npy":
        raise ConfigError(f"prior output must end in .npy, got {out}")
    write_npy(out, prior)
    write_png(out.with_suffix(".png"), np.rint(prior * 255).astype(np.uint8))
    write_json(out.with_suffix(".json"), {
        "dataset": dataset, "prepared": str(prepared), "mode": "parametric" if config.parametric else "labels",
        "frames": frames, "size": list(prior.shape), "config": to_dict(config),
        "range": [float(prior.min()), float(prior.max())],
    })
    return PriorResult(prior, frames, out)


def load_prior(path: str | Path, size: tuple[int, int]) -> np.ndarray:
    """Read a prior .npy (float32 (h, w), values in (0, 1)) and resize it bilinearly to ``size`` (H, W).

    Raises:
        DataError: not 2-D, non-finite, outside [0, 1], or of an aspect ratio that differs from
            ``size`` by more than 10% (a prior made for another dataset or crop).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "a prior .npy written by `psvdata prior`", "no such file")
    try:
        prior = np.load(path)
    except (ValueError, OSError) as exc:
        raise DataError(path, "a prior .npy written by `psvdata prior`", f"an unreadable file ({exc})") from exc
    if prior.ndim != 2 or min(prior.shape) < 2:
        raise DataError(path, "a 2-D (H, W) prior", f"an array of shape {prior.shape}")
    if not np.issubdtype(prior.dtype, np.floating) or not np.isfinite(prior).all():
        raise DataError(path, "finite float probabilities", f"dtype {prior.dtype} with non-finite values")
    if prior.min() < 0 or prior.max() > 1:
        raise DataError(path, "probabilities in [0, 1]", f"values in [{prior.min():.3g}, {prior.max():.3g}]")
    aspect, want = prior.shape[1] / prior.shape[0], size[1] / size[0]
    if abs(aspect / want - 1) > 0.1:
        raise DataError(path, f"a prior of the input's aspect ratio ({size[0]}x{size[1]}, W/H = {want:.2f})",
                        f"shape {prior.shape} (W/H = {aspect:.2f})",
                        "build the prior from the same dataset (psvdata prior) or pass the matching --input-size")
    return cv2.resize(prior.astype(np.float32), (size[1], size[0]), interpolation=cv2.INTER_LINEAR)
