"""``psvnet predict``: thin CLI over :func:`psvnet.predict.predict`."""

from __future__ import annotations

import click

from psvdata.cli.common import check_device, user_errors


@click.command()
@click.option("--checkpoint", required=True, help="model.pt written by psvnet train")
@click.option("--input", "input_", required=True, help="prepared folder (index.csv) or image folder")
@click.option("--out", required=True, help="output folder")
@click.option("--method", default=None, help="expected method (error if the checkpoint holds another)")
@click.option("--split", default=None, help="prepared split to run (default: all frames)")
@click.option("--batch", type=click.IntRange(min=1), default=4, show_default=True)
@click.option("--device", default="cpu", show_default=True)
@click.option("--head", default=None, help="sub-network (PSV-Net only: net2 default, net1, prior)")
@click.option("--fit", type=click.Choice(["resize", "bottom_crop"]), default="resize", show_default=True)
@click.option("--overlay/--no-overlay", default=True, show_default=True)
@user_errors
def predict(checkpoint: str, input_: str, out: str, method: str | None, split: str | None, batch: int, device: str,
            head: str | None, fit: str, overlay: bool) -> None:
    """Write <frame>_mask.png, <frame>_overlay.png and (PSV-Net) <frame>_polyline.json for every frame."""
    from psvnet.predict import PredictConfig
    from psvnet.predict import predict as run_predict

    config = PredictConfig(checkpoint=checkpoint, input=input_, out=out, method=method, split=split, batch=batch,
                           device=check_device(device), head=head, fit=fit, overlay=overlay)  # type: ignore[arg-type]
    written = run_predict(config)
    click.echo(f"{len(written)} masks written to {out}")
