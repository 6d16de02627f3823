"""``psvdata prior --dataset D --prepared P``: thin CLI over :func:`psvdata.prior.make_prior`."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import DEFAULT_PARAMS, config_from_params, params_option, user_errors
from psvdata.config import read_params
from psvdata.errors import ConfigError
from psvdata.readers import DATASETS

# Built-in per-dataset defaults over PriorConfig's (equal to params.yaml's prior.<dataset>): INDOOR has no
# labels, so its prior is the parametric shape.
DATASET_DEFAULTS: dict[str, dict] = {
    "indoor": {"parametric": True, "size": [96, 128], "horizon": 0.45, "top_width": 0.15, "bottom_width": 0.5},
    "route_outdoor": {"parametric": True, "n": 3, "horizon": 0.46, "top_width": 0.02, "bottom_width": 0.39},
}


@click.command()
@click.option("--dataset", required=True, type=click.Choice(DATASETS), help="dataset (params section prior.<dataset>)")
@click.option("--prepared", required=True, type=click.Path(path_type=Path), help="prepared folder")
@click.option("--n", type=int, help="number of labelled frames averaged")
@click.option("--seed", type=int, help="seed of the frame draw")
@click.option("--alpha", type=float, help="smoothing: (count + alpha) / (n + 2 alpha)")
@click.option("--size", type=(int, int), default=None, help="prior size H W (default: most common frame size)")
@click.option("--split", help="prepared split the frames come from (default train)")
@click.option("--parametric/--from-labels", default=None, help="parametric lower-middle prior (no labels needed)")
@click.option("--out", type=click.Path(path_type=Path), help="output .npy (default <prepared>/prior.npy)")
@click.option("--section", help="params section prior.<section> to read (default: the dataset's), e.g. the "
              "parametric shape of a deployment world seen with another camera")
@params_option("prior.<dataset>")
@user_errors
def prior(dataset: str, prepared: Path, n: int | None, seed: int | None, alpha: float | None,
          size: tuple[int, int] | None, split: str | None, parametric: bool | None, out: Path | None,
          section: str | None, params_path: Path | None) -> None:
    """Write the Net-I prior (.npy, .png preview, .json sidecar) of a prepared folder."""
    from psvdata.prior import PriorConfig, make_prior

    flags = {"n": n, "seed": seed, "alpha": alpha, "size": list(size) if size else None, "split": split,
             "parametric": parametric}
    if section is not None and section not in DATASET_DEFAULTS:
        path = params_path or DEFAULT_PARAMS
        if not read_params(path, "prior", section):
            raise ConfigError(f"--section {section}: expected a section prior.{section} in {path}, found none "
                              f"(sections: {', '.join(sorted(read_params(path, 'prior'))) or 'none'})")
    config = config_from_params(PriorConfig, params_path, ("prior", section or dataset), flags,
                                base=DATASET_DEFAULTS.get(section or dataset))
    result = make_prior(prepared, config, out=out, dataset=dataset)
    h, w = result.prior.shape
    mode = "parametric" if config.parametric else f"{len(result.frames)} labelled {config.split} frames"
    click.echo(f"prior {dataset}: {h}x{w} from {mode}, range [{result.prior.min():.3f}, {result.prior.max():.3f}] "
               f"-> {result.out} (+ .png, .json)")
