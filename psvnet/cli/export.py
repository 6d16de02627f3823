"""``psvnet export``: a checkpoint as a KITTI road benchmark submission or as an ONNX graph (thin CLIs over
:mod:`psvnet.export.kitti` and :mod:`psvnet.export.onnx`)."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import check_device, comma_list, user_errors
from psvnet.cli.train import parse_size


@click.group()
def export() -> None:
    """Export a trained checkpoint (KITTI benchmark submission, ONNX)."""


@export.command("kitti-benchmark")
@click.option("--checkpoint", required=True, type=click.Path(path_type=Path), help="model.pt of psvnet train.")
@click.option("--root", required=True, type=click.Path(path_type=Path), help="Raw KITTI road tree (holds testing/).")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Output folder.")
@click.option("--split", type=click.Choice(["testing", "training"]), default="testing", show_default=True)
@click.option("--categories", default="um,umm,uu", show_default=True, help="Comma-separated categories.")
@click.option("--depth-source", type=click.Choice(["velodyne", "depth_u16"]), default=None,
              help="Depth used for the normals [as the checkpoint's training data, else velodyne].")
@click.option("--densify", type=click.Choice(["linear", "nearest", "none"]), default=None,
              help="Densification of the scan [as the checkpoint's training data, else linear].")
@click.option("--head", default=None, help="Sub-network (PSV-Net: net2 default, net1).")
@click.option("--fit", type=click.Choice(["resize", "bottom_crop"]), default="resize", show_default=True)
@click.option("--device", default="cpu", show_default=True)
@click.option("--zip/--no-zip", "make_zip", default=True, show_default=True, help="Also write kitti_road_bev.zip.")
@user_errors
def kitti_benchmark(checkpoint: Path, root: Path, out: Path, split: str, categories: str, depth_source: str | None,
                    densify: str | None, head: str | None, fit: str, device: str, make_zip: bool) -> None:
    """KITTI road benchmark submission: bev/<cat>_road_<idx>.png, perspective/ maps, kitti_road_bev.zip."""
    from psvnet.export.kitti import KittiBenchmarkConfig, export_kitti_benchmark

    config = KittiBenchmarkConfig(split=split, categories=tuple(comma_list(categories) or ()),
                                  depth_source=depth_source, densify=densify, head=head, fit=fit,  # type: ignore[arg-type]
                                  device=check_device(device), zip=make_zip)
    result = export_kitti_benchmark(checkpoint, root, out, config)
    click.echo(f"{len(result.names)} submission files in {result.bev_dir}"
               + (f"; upload {result.zip_path}" if result.zip_path else ""))


@export.command("onnx")
@click.option("--checkpoint", required=True, type=click.Path(path_type=Path), help="model.pt of a PSV-Net run.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="The .onnx file to write.")
@click.option("--size", default=None, help="HxW of the images the graph takes [the checkpoint's input size].")
@click.option("--check/--no-check", default=True, show_default=True,
              help="Run the graph with onnxruntime and report the max vertex difference against PyTorch.")
@click.option("--sne-out", type=click.Path(path_type=Path), default=None,
              help="Also write the SNE normal step (depth + intrinsics -> normals at --size) as a graph here.")
@user_errors
def onnx(checkpoint: Path, out: Path, size: str | None, check: bool, sne_out: Path | None) -> None:
    """PSV-Net's E2 (image -> polyline) as an ONNX graph with a dynamic batch axis (+ the SNE step)."""
    from psvnet.export.onnx import export_onnx

    result = export_onnx(checkpoint, out, parse_size(size), check=check, sne_out=sne_out)
    h, w = result.size
    click.echo(f"E2 -> {result.path}: image (B, {result.channels}, {h}, {w}) -> polyline (B, {result.vertices}, 2)"
               + ("" if result.max_error_px is None else
                  f"; onnxruntime vs PyTorch max vertex error {result.max_error_px:.2e} px"))
    if result.sne_path is not None:
        click.echo(f"SNE -> {result.sne_path}: depth (B, 1, {h}, {w}) + intrinsics (B, 4) -> normals (B, 3, {h}, {w})"
                   + ("" if result.sne_max_error is None else
                      f"; onnxruntime vs sne_normals max difference {result.sne_max_error:.2e}"))
