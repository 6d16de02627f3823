"""``psvdata fidelity --prepared NAME=PATH[@SPLIT] ... --out FILE.json``: thin CLI over
:func:`psvdata.fidelity.folder_stats` (how much synthetic prepared data resembles real data)."""

from __future__ import annotations

from pathlib import Path

import click

from psvdata.cli.common import user_errors


def parse_prepared(text: str) -> tuple[str, Path, str | None]:
    """``NAME=PATH[@SPLIT]`` -> (name, path, split or None); click.BadParameter when malformed."""
    name, sep, rest = text.partition("=")
    path, at, split = rest.rpartition("@") if "@" in rest else (rest, "", "")
    if not sep or not name or not path or (at and not split):
        raise click.BadParameter(f"expected NAME=PATH[@SPLIT], got {text!r}", param_hint="--prepared")
    return name, Path(path), split or None


@click.command()
@click.option("--prepared", "prepared", multiple=True, required=True, metavar="NAME=PATH[@SPLIT]",
              help="a prepared folder to measure, its column name and optionally one split (repeatable)")
@click.option("--pairs", "pairs", multiple=True, metavar="NAME=DIR",
              help="RGB + GT pairs without depth in ORFD's layout (image_data/, gt_image/): colour edges and "
                   "region shape only (repeatable)")
@click.option("--input-size", type=(int, int), default=None, metavar="H W",
              help="also measure at this network input size (normals area-averaged, labels nearest)")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="JSON output; the Markdown table is written beside it (.md)")
@user_errors
def fidelity(prepared: tuple[str, ...], pairs: tuple[str, ...], input_size: tuple[int, int] | None,
             out: Path) -> None:
    """Statistics of normals, colour and labels of prepared folders side by side (synthetic vs real)."""
    from psvdata.fidelity import folder_stats, markdown_table, pairs_stats
    from psvdata.io import write_json, write_text

    specs = [parse_prepared(text) for text in prepared]
    pair_specs = [parse_prepared(text) for text in pairs]
    if any(split for _, _, split in pair_specs):
        raise click.BadParameter(f"expected NAME=DIR, got {pairs}", param_hint="--pairs")
    names = [name for name, _, _ in specs + pair_specs]
    if len(set(names)) != len(names):
        raise click.BadParameter(f"column names must differ, got {names}", param_hint="--prepared")
    folders = {name: folder_stats(path, split, input_size) for name, path, split in specs}
    folders |= {name: pairs_stats(path, input_size) for name, path, _ in pair_specs}
    table = markdown_table(folders)
    write_json(out, {"input_size": list(input_size) if input_size else None, "folders": folders})
    write_text(out.with_suffix(".md"), table)
    click.echo(table, nl=False)
    click.echo(f"-> {out} (+ {out.with_suffix('.md').name})", err=True)
