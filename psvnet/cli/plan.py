"""``psvnet plan``: choose a motion primitive over a navigable mask (or a checkpoint's prediction), drive the
synthetic receding-horizon route (on the rendered truth masks, or a checkpoint's predictions; plain, outdoor or
indoor world, one seed or several), or render a route world's unlabelled training frames. The work is done by
:mod:`psvnet.planner.run`; this command parses, refuses options its mode does not use, calls and reports."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import UserError, load_params, params_option, user_errors

ROUTE_UNUSED = ("image_path", "calib_path", "calib_size", "prepared", "split", "frame", "goal")
ROUTE_ONLY = ("world", "seeds", "write_frames")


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
@click.option("--route", is_flag=True, help="Drive the synthetic route (receding horizon): GIF + CSV + JSON.")
@click.option("--world", type=click.Choice(["plain", "outdoor", "indoor"]),
              help="With --route: the route world (default: planner.route.world).")
@click.option("--seeds", help="With --route: comma-separated route seeds, e.g. 0,1,2 (default: the world's "
              "seeds; none: its single seed). Each seed writes OUT/seed_<s>/ and OUT/summary.json lists them.")
@click.option("--write-frames", type=click.Path(file_okay=False, path_type=Path),
              help="With --route: render the world's unlabelled training frames (its train_seeds, or --seeds) "
              "into this raw INDOOR tree (psvdata convert indoor prepares it) instead of driving a test route.")
@click.option("--goal", default="0", show_default=True,
              help="Heading in degrees (positive right), or a ground point 'x,z' in metres (vehicle frame).")
@params_option("planner (and planner.route)")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Output folder (required but "
              "with --write-frames).")
@click.option("--no-progress", is_flag=True, help="Hide the progress bar.")
@user_errors
def plan(mask_path: Path | None, image_path: Path | None, calib_path: Path | None, calib_size: str | None,
         checkpoint: Path | None, prepared: Path | None, split: str, frame: str | None, route: bool,
         world: str | None, seeds: str | None, write_frames: Path | None, goal: str, params_path: Path | None,
         out: Path | None, no_progress: bool) -> None:
    """Choose a motion primitive (JSON + picture), drive the synthetic route (--route, optionally on a
    checkpoint's predictions with --checkpoint), or render its training frames (--route --write-frames)."""
    from psvnet.planner import run as planner_run
    from psvnet.planner.files import write_plan
    from psvnet.planner.plan import Goal

    ctx = click.get_current_context()
    given = {name for name in ctx.params if ctx.get_parameter_source(name) != click.core.ParameterSource.DEFAULT}
    flag = {p.name: p.opts[0] for p in ctx.command.params if isinstance(p, click.Option)}
    if route:
        unused = [flag[n] for n in ROUTE_UNUSED if n in given]
        if write_frames is not None:
            unused += [flag[n] for n in ("checkpoint", "out") if n in given]
        if unused:
            raise UserError(f"--route does not use {', '.join(unused)}"
                            f"{' with --write-frames' if write_frames is not None else ''}; drop "
                            f"{'it' if len(unused) == 1 else 'them'}")
    else:
        only = [flag[n] for n in ROUTE_ONLY if n in given]
        if only:
            raise UserError(f"{', '.join(only)} only work{'s' if len(only) == 1 else ''} with --route")
    modes = [m for m, on in (("--mask", mask_path), ("--checkpoint", checkpoint and not route), ("--route", route))
             if on]
    if len(modes) != 1:
        raise click.UsageError(f"give exactly one of --mask, --checkpoint or --route (got {modes or 'none'})")
    if out is None and write_frames is None:
        raise UserError("--out is required (the output folder)")
    planner_config, route_config = planner_run.route_configs(load_params(params_path, "planner"),
                                                             world if route else "plain")

    if route and write_frames is not None:
        frames = planner_run.write_route_frames(planner_config, route_config, write_frames, seeds=_seeds(seeds),
                                                progress=not no_progress)
        click.echo(f"route frames ({route_config.world}): {frames} frames -> {write_frames}")
        return
    if route:
        predictor, source = (None, None)
        if checkpoint is not None:
            from psvnet.planner.files import route_predictor

            predictor, source = route_predictor(checkpoint)
        runs = planner_run.drive_routes(planner_config, route_config, out, seeds=_seeds(seeds), predictor=predictor,
                                        source=source, progress=not no_progress)
        for r in runs:
            summary = r.summary
            click.echo(f"route {route_config.world} seed {r.seed}: {summary['status']} on "
                       f"{summary['mask_source']} masks (mean IoU {summary['mean_mask_iou']:.3f}): "
                       f"{summary['frames']} frames, {summary['collisions']} collisions, min clearance "
                       f"{summary['min_clearance_m']} m -> {r.out}")
        return

    try:
        target = Goal.parse(goal)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--goal") from exc
    try:
        item, planner, result = planner_run.plan_one(
            planner_config, target, mask_path=mask_path, image_path=image_path, calib_path=calib_path,
            calib_size=None if calib_size is None else _size(calib_size), checkpoint=checkpoint,
            prepared=prepared, split=split, frame=frame)
    except ValueError as exc:  # --checkpoint without --input; the mask, --calib and --calib-size disagree
        raise UserError(str(exc)) from exc
    write_plan(out, planner_config, item, target, planner, result)
    if result.feasible:
        click.echo(f"primitive {result.index} (curvature {result.chosen_curvature:+.4f} 1/m, "
                   f"cost {result.cost[result.index]:.4f}) -> {out}")
    else:
        click.echo(f"{result.reason} -> {out}")


def _seeds(text: str | None) -> tuple[int, ...] | None:
    """``"0,1,2"`` -> (0, 1, 2); None stays None."""
    if text is None:
        return None
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts or not all(p.lstrip("-").isdigit() for p in parts):
        raise click.BadParameter(f"expected comma-separated integers, got {text!r}", param_hint="--seeds")
    return tuple(int(p) for p in parts)


def _size(text: str) -> tuple[int, int]:
    """``"375,1242"`` -> (375, 1242)."""
    parts = text.split(",")
    if len(parts) != 2 or not all(p.strip().isdigit() and int(p) > 0 for p in parts):
        raise click.BadParameter(f"expected H,W in pixels, got {text!r}", param_hint="--calib-size")
    return int(parts[0]), int(parts[1])
