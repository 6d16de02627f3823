"""Inference speed of SNE-RoadSeg, OFF-Net and PSV-Net's E2 in one run (issue 5, item 6).

Each method is built from the registry with random weights (speed does not depend on them), put in
eval mode and timed on ``method.predict`` (batch 1, as the paper): PSV-Net's ``predict`` runs only
E2 (IFE + GCN, mask rendered), the baselines their whole network plus the softmax. The median of
``repeats`` timed calls after ``warmup`` untimed ones is reported as frames per second.

Run: ``python -m psvnet.inference_bench --size 192x624 --size 384x1248 --repeats 5``.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field
from typing import Any

import click
import numpy as np
import torch
from tqdm import tqdm

from psvnet.methods import build_method

DEFAULT_METHODS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("psv", "PSV-Net E2 (paper profile)", {"vertices": 30, "net1_base": 16, "net2_base": 16, "gcn_hidden": 192,
                                           "gcn_blocks": 6}),
    ("sne", "SNE-RoadSeg-18", {"depth": 18}),
    ("sne", "SNE-RoadSeg-152", {"depth": 152}),
    ("off", "OFF-Net-b0", {"variant": "b0"}),
    ("off", "OFF-Net-b2", {"variant": "b2"}),
)


@dataclass(frozen=True)
class BenchConfig:
    """What to time.

    Attributes:
        sizes: input sizes (H, W) in pixels.
        methods: (registry name, label, method params) triples.
        repeats: timed calls per method and size (the median is reported).
        warmup: untimed calls first.
        device: torch device (``cpu``, ``cuda``).
        threads: torch CPU threads (0 keeps torch's default).
        seed: seed of the random weights and inputs.
    """

    sizes: tuple[tuple[int, int], ...] = ((192, 624), (384, 1248))
    methods: tuple[tuple[str, str, dict[str, Any]], ...] = field(default=DEFAULT_METHODS)
    repeats: int = 5
    warmup: int = 1
    device: str = "cpu"
    threads: int = 0
    seed: int = 0


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def bench_inference(config: BenchConfig) -> list[dict[str, Any]]:
    """Time ``predict`` of every method at every size.

    At each size all methods are built first and the timed calls go round-robin (one call of each
    method per round), so a change in machine load affects every method alike.

    Returns:
        One row per (method, size): ``method``, ``label``, ``size`` "HxW", ``params_m`` (millions,
        the whole method: PSV-Net's count includes Net-I, which does not run at inference),
        ``median_s``, ``fps``, ``device``; a method whose module is missing gets ``error`` instead.
    """
    if config.threads > 0:
        torch.set_num_threads(config.threads)
    device = torch.device(config.device)
    rows: list[dict[str, Any]] = []
    rounds = config.warmup + config.repeats
    progress = tqdm(total=len(config.sizes) * len(config.methods) * rounds, desc="inference bench", unit="call")
    for h, w in config.sizes:
        generator = torch.Generator().manual_seed(config.seed)
        batch = {"rgb": torch.rand(1, 3, h, w, generator=generator).to(device),
                 "normals": (torch.rand(1, 3, h, w, generator=generator) * 2 - 1).to(device)}
        prior = np.full((h, w), 0.5, np.float32)
        built: list[tuple[dict[str, Any], Any]] = []
        for name, label, params in config.methods:
            row: dict[str, Any] = {"method": name, "label": label, "size": f"{h}x{w}", "device": str(device)}
            torch.manual_seed(config.seed)
            try:
                method = build_method(name, params, (h, w), prior).to(device).eval()
            except ImportError as exc:
                rows.append({**row, "error": f"not available ({exc})"})
                progress.update(rounds)
                continue
            row["params_m"] = sum(p.numel() for p in method.parameters()) / 1e6
            built.append((row, method))
        times: list[list[float]] = [[] for _ in built]
        with torch.inference_mode():
            for r in range(rounds):
                for (_, method), record in zip(built, times, strict=True):
                    _sync(device)
                    start = time.perf_counter()
                    method.predict(batch)
                    _sync(device)
                    if r >= config.warmup:
                        record.append(time.perf_counter() - start)
                    progress.update(1)
        for (row, _), record in zip(built, times, strict=True):
            median = statistics.median(record)
            rows.append({**row, "median_s": median, "fps": 1.0 / median})
        del built
    progress.close()
    order = {label: i for i, (_, label, _) in enumerate(config.methods)}
    rows.sort(key=lambda r: (config.sizes.index(tuple(int(v) for v in r["size"].split("x"))), order[r["label"]]))
    return rows


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table (frames per second per method and size), for the README."""
    sizes = list(dict.fromkeys(r["size"] for r in rows))
    labels = list(dict.fromkeys(r["label"] for r in rows))
    params = {r["label"]: r["params_m"] for r in rows if "params_m" in r}
    cell = {(r["label"], r["size"]): ("n/a" if "error" in r else f"{r['fps']:.2f}") for r in rows}
    lines = ["| method | parameters (M) | " + " | ".join(f"fps at {s}" for s in sizes) + " |",
             "|---|---|" + "---|" * len(sizes)]
    for label in labels:
        n = f"{params[label]:.1f}" if label in params else "n/a"
        lines.append(f"| {label} | {n} | " + " | ".join(cell.get((label, s), "n/a") for s in sizes) + " |")
    return "\n".join(lines)


def _parse_size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise click.BadParameter(f"expected HxW such as 192x624, got {text!r}") from exc
    return h, w


@click.command()
@click.option("--size", "sizes", multiple=True, default=("192x624", "384x1248"), show_default=True,
              help="Input size HxW (repeatable).")
@click.option("--repeats", default=5, show_default=True, help="Timed calls per method and size (median).")
@click.option("--warmup", default=1, show_default=True, help="Untimed calls first.")
@click.option("--device", default="cpu", show_default=True, help="torch device.")
@click.option("--threads", default=0, show_default=True, help="torch CPU threads (0: torch default).")
def main(sizes: tuple[str, ...], repeats: int, warmup: int, device: str, threads: int) -> None:
    """Print inference frames per second of PSV-Net E2, SNE-RoadSeg and OFF-Net as a Markdown table."""
    config = BenchConfig(sizes=tuple(_parse_size(s) for s in sizes), repeats=repeats, warmup=warmup,
                         device=device, threads=threads)
    rows = bench_inference(config)
    click.echo(markdown_table(rows))
    click.echo(f"device {device}, threads {torch.get_num_threads()}, median of {repeats} after {warmup} warm-up")


if __name__ == "__main__":
    main()
