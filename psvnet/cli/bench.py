"""``psvnet bench``: thin CLI over :func:`psvnet.bench.bench`."""

from __future__ import annotations

import json
from pathlib import Path

import click

from psvdata.cli.common import load_params, user_errors
from psvnet.cli.train import parse_size


@click.command()
@click.option("--json", "json_path", type=click.Path(path_type=Path), help="write the results as JSON here")
@click.option("--repeats", type=int, default=5, show_default=True)
@click.option("--threads", type=int, default=2, show_default=True)
@click.option("--size", "sizes", multiple=True, help="inference size HxW (repeatable; default 192x624, 384x1248)")
@click.option("--method", "methods", multiple=True, help="methods to include (default: all registered)")
@click.option("--params", "params_path", type=click.Path(path_type=Path), default=None,
              help="params file whose train.<method> sections configure the methods (e.g. the paper profile)")
@click.option("--no-naive", is_flag=True, help="skip the naive all-edges renderer (slow)")
@click.option("--variants", type=click.Choice(["demo", "paper", "both"]), default="demo", show_default=True,
              help="inference variants: demo (PSV demo, SNE-18, OFF-b0), paper (PSV paper, SNE-152, OFF-b2)")
@click.option("--no-planner", is_flag=True, help="skip the planning-step benchmark")
@click.option("--no-onnx", is_flag=True, help="skip PSV-Net's E2 in onnxruntime beside PyTorch")
@click.option("--end-to-end", is_flag=True,
              help="also time psvnet.Predictor from a raw KITTI depth frame to the mask at label size")
@click.option("--real", "real_root", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="real sample files for --end-to-end (default ../shared/data/real; a synthetic frame if absent)")
@user_errors
def bench(json_path: Path | None, repeats: int, threads: int, sizes: tuple[str, ...], methods: tuple[str, ...],
          params_path: Path | None, no_naive: bool, variants: str, no_planner: bool, no_onnx: bool,
          end_to_end: bool, real_root: Path | None) -> None:
    """Renderer fwd+bwd (banded vs naive), inference fps per method, one training step per network."""
    from psvdata.io import write_json
    from psvnet.bench import DEMO_VARIANTS, PAPER_VARIANTS, BenchConfig, markdown_table
    from psvnet.bench import bench as run_bench
    from psvnet.methods import METHODS

    names = tuple(methods) or tuple(METHODS)
    # without --params the built-in method defaults; a given --params must exist (load_params says so)
    train = load_params(params_path, "train") if params_path is not None else {}
    params = {m: dict(train.get(m) or {}) for m in names} if params_path is not None else {}
    chosen = {"demo": DEMO_VARIANTS, "paper": PAPER_VARIANTS, "both": DEMO_VARIANTS + PAPER_VARIANTS}[variants]
    kwargs = {"repeats": repeats, "threads": threads, "methods": names, "params": params, "naive": not no_naive,
              "variants": tuple(v for v in chosen if v[0] in names), "planner": not no_planner,
              "onnx": not no_onnx, "end_to_end": end_to_end, "real_root": None if real_root is None else str(real_root)}
    if sizes:
        kwargs["sizes"] = tuple(parse_size(s) for s in sizes)
    result = run_bench(BenchConfig(**kwargs))
    r = result["renderer"]
    click.echo(f"renderer {r['size'][0]}x{r['size'][1]}, {r['vertices']}+{r['aux']} vertices, fwd+bwd: "
               f"polygon {r['polygon_s']:.3f} s, triangles {r['triangles_s']:.3f} s"
               + (f", naive {r['naive_s']:.3f} s ({r['naive_over_polygon']:.0f}x polygon)" if "naive_s" in r else ""))
    click.echo(markdown_table(result["inference"]))
    for name, v in result["train_step"].items():
        click.echo(f"train step {name}: " + (f"{v['seconds']:.3f} s (batch {v['batch']}, {v['size'][0]}x"
                                             f"{v['size'][1]})" if "seconds" in v else v["error"]))
    if "planner" in result:
        p = result["planner"]
        click.echo(f"planner {p['n_primitives']} primitives at {p['size'][0]}x{p['size'][1]}: "
                   f"median {p['median_ms']:.2f} ms per frame")
    for row in result.get("onnx", []):
        click.echo(f"{row['label']} at {row['size']} (batch 1): PyTorch {row['torch_fps']:.1f} fps, onnxruntime "
                   f"{row['onnxruntime']} {row['onnxruntime_fps']:.1f} fps, max vertex difference "
                   f"{row['max_error_px']:.1e} px")
    for row in result.get("end_to_end", []):
        stages = ", ".join(f"{k} {v:.1f}" for k, v in row["stages_ms"].items())
        click.echo(f"end to end, {row['label']}, E2 in {row['engine']}, at {row['size']} (mask at {row['label_size']}, "
                   f"{row['input']}): "
                   f"{row['fps']:.1f} fps; median ms of its parts: {stages}")
    if json_path is not None:
        write_json(json_path, result)
        click.echo(f"-> {json_path}")
    else:
        click.echo(json.dumps(result, indent=2))
