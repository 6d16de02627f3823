"""``psvnet plan``: choose a motion primitive over a navigable mask (or a checkpoint's prediction), or drive
the synthetic receding-horizon route (on the rendered truth masks, or a checkpoint's predictions)."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from psvdata.cli.common import UserError, load_params, params_option, user_errors
from psvdata.config import build_config
from psvdata.errors import DataError


@click.command()
@click.option("--mask", "mask_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Navigable mask PNG (prepared label 1/0/255, or 0/255).")
@click.option("--image", "image_path", type=click.Path(dir_okay=False, path_type=Path),
              help="RGB picture under the overlay (with --mask; default: the mask).")
@click.option("--calib", "calib_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Prepared calib JSON or KITTI calib .txt (with --mask; default: the planner config's camera).")
@click.option("--calib-size", help="H,W the calibration refers to (default: the mask's size).")
@click.option("--checkpoint", type=click.Path(dir_okay=False, path_type=Path),
              help="Trained checkpoint: plan on its prediction for --input (with --route: predict every frame).")
@click.option("--input", "prepared", type=click.Path(file_okay=False, path_type=Path),
              help="Prepared folder holding the frame (with --checkpoint).")
@click.option("--split", default="test", show_default=True, help="Split of --input.")
@click.option("--frame", help="Frame of --input (default: the split's first).")
@click.option("--route", is_flag=True, help="Drive the synthetic route (receding horizon): GIF + CSV.")
@click.option("--goal", default="0", show_default=True,
              help="Heading in degrees (positive right), or a ground point 'x,z' in metres (vehicle frame).")
@params_option("planner (and planner.route)")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Output folder.")
@click.option("--no-progress", is_flag=True, help="Hide the progress bar.")
@user_errors
def plan(mask_path: Path | None, image_path: Path | None, calib_path: Path | None, calib_size: str | None,
         checkpoint: Path | None, prepared: Path | None, split: str, frame: str | None, route: bool, goal: str,
         params_path: Path | None, out: Path, no_progress: bool) -> None:
    """Choose a motion primitive (JSON + picture), or run the synthetic route (--route, optionally on a
    checkpoint's predictions with --checkpoint)."""
    from psvdata.io import read_png
    from psvnet.planner.config import PlannerConfig
    from psvnet.planner.files import (
        PlanInput,
        input_from_checkpoint,
        plan_input,
        read_mask,
        route_predictor,
        write_plan,
        write_route,
    )
    from psvnet.planner.plan import Goal, make_planner
    from psvnet.planner.route import RouteConfig, run_route

    modes = [m for m, on in (("--mask", mask_path), ("--checkpoint", checkpoint and not route), ("--route", route))
             if on]
    if len(modes) != 1:
        raise click.UsageError(f"give exactly one of --mask, --checkpoint or --route (got {modes or 'none'})")
    section = dict(load_params(params_path, "planner"))
    route_section = section.pop("route", {}) or {}
    config = build_config(PlannerConfig, section, where="planner")

    if route:
        route_config = build_config(RouteConfig, route_section, where="planner.route")
        planner = make_planner(config, route_config.image_size)
        predictor, source = (None, None) if checkpoint is None else route_predictor(checkpoint)
        result = run_route(planner, route_config, predictor=predictor, keep_frames=True, progress=not no_progress)
        summary = write_route(out, config, route_config, result, source=source)
        click.echo(f"route {summary['status']} on {summary['mask_source']} masks (mean IoU "
                   f"{summary['mean_mask_iou']:.3f}): {summary['frames']} frames, {summary['collisions']} "
                   f"collisions, min clearance {summary['min_clearance_m']} m -> {out}")
        return

    try:
        target = Goal.parse(goal)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--goal") from exc
    if checkpoint is not None:
        if prepared is None:
            raise click.UsageError("--checkpoint needs --input (a prepared folder)")
        item = input_from_checkpoint(checkpoint, prepared, split, frame)
    else:
        mask = read_mask(mask_path)
        image = None if image_path is None else read_png(image_path, mode="rgb")
        if image is not None and image.shape[:2] != mask.shape:
            raise DataError(image_path, f"an image of the mask's size {mask.shape}", f"size {image.shape[:2]}")
        size = None if calib_size is None else _size(calib_size)
        calib = None if calib_path is None else _read_calib(calib_path)
        item = PlanInput(mask, image, calib, size,
                         {"mask": str(mask_path), "image": None if image_path is None else str(image_path),
                          "calib": None if calib_path is None else str(calib_path)})
    try:
        planner, result = plan_input(config, item, target)
    except ValueError as exc:  # the mask, --calib and --calib-size disagree (sizes, camera height)
        raise UserError(str(exc)) from exc
    write_plan(out, config, item, target, planner, result)
    if result.feasible:
        click.echo(f"primitive {result.index} (curvature {result.chosen_curvature:+.4f} 1/m, "
                   f"cost {result.cost[result.index]:.4f}) -> {out}")
    else:
        click.echo(f"{result.reason} -> {out}")


def _read_calib(path: Path) -> dict:
    """The calibration of ``--calib`` when its ``K`` is a valid pinhole matrix and every number in it is
    finite, else a DataError naming the file."""
    from psvdata.readers.base import check_finite, check_intrinsics
    from psvnet.planner.files import read_calib

    try:
        calib = read_calib(path)
    except DataError:
        raise
    except (ValueError, TypeError) as exc:  # a JSON value that is not a number or a matrix of numbers
        raise DataError(path, "numbers (or matrices of numbers) as calibration values", str(exc)) from exc
    if "K" not in calib:
        raise DataError(path, "a calibration with 'K' (3x3)", f"keys {sorted(calib)}")
    for key, value in calib.items():
        if isinstance(value, np.ndarray) or isinstance(value, (int, float)) and not isinstance(value, bool):
            check_finite(path, key, value)
    if np.shape(calib["K"]) != (3, 3):
        raise DataError(path, "'K' of shape 3x3", f"shape {np.shape(calib['K'])}")
    check_intrinsics(path, calib["K"])
    return calib


def _size(text: str) -> tuple[int, int]:
    """``"375,1242"`` -> (375, 1242)."""
    parts = text.split(",")
    if len(parts) != 2 or not all(p.strip().isdigit() and int(p) > 0 for p in parts):
        raise click.BadParameter(f"expected H,W in pixels, got {text!r}", param_hint="--calib-size")
    return int(parts[0]), int(parts[1])
