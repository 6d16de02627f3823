"""Many machines: the shard folders of ``convert(shard=(I, N))`` and their merge (``merge=True``).

``shard=(I, N)`` converts every N-th planned frame starting at the I-th (the plan is sorted, so the shards
are disjoint, cover the dataset and do not depend on where they run) into its own complete prepared folder
``OUT/shards/IIII-of-NNNN`` (manifest, index, records, resume included). ``merge=True`` hard-links (copies
across file systems) the frames and records of all N shards into ``OUT``; the runner
(:mod:`psvdata.convert.runner`) then finishes as a run in which every frame must already be up to date.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from psvdata.errors import ConfigError, DataError
from psvdata.io import ensure_dir
from psvdata.layout import MANIFEST_FILE

SHARDS_DIR = "shards"  # <prepared>/shards/IIII-of-NNNN/: the prepared folder of one shard (``--shard I/N``)


def check_shard(shard: tuple[int, int]) -> tuple[int, int]:
    """``(I, N)`` as ints with ``1 <= I <= N``, else a ConfigError."""
    index, count = (int(v) for v in shard)
    if not 1 <= index <= count:
        raise ConfigError(f"shard: expected I/N with 1 <= I <= N, got {index}/{count}")
    return index, count


def shard_folder(out: Path, shard: tuple[int, int]) -> Path:
    """``OUT/shards/IIII-of-NNNN``: where shard I of N writes its prepared folder."""
    index, count = check_shard(shard)
    return out / SHARDS_DIR / f"{index:04d}-of-{count:04d}"


def link_shards(out: Path) -> int:
    """Hard-link (copy where linking fails) every file of the shard folders under ``out / SHARDS_DIR`` that
    belongs to a frame (``<split>/<modality>/`` and ``records/``) into ``out``; returns N.

    Raises:
        DataError: no shard folders, shards of different N, a shard of 1..N missing, or a shard whose
            manifest is not ``complete``.
    """
    root = out / SHARDS_DIR
    found = sorted(p.name for p in root.glob("*-of-*") if p.is_dir()) if root.is_dir() else []
    if not found:
        raise DataError(root, "the shard folders written by convert --shard I/N", "none",
                        "run every shard with the same --out first")
    counts = {int(name.split("-of-")[1]) for name in found}
    count = max(counts)
    expected = [shard_folder(out, (i, count)).name for i in range(1, count + 1)]
    if len(counts) != 1 or found != expected:
        missing = sorted(set(expected) - set(found))
        raise DataError(root, f"shards 1..{count} of {count}", str(found) + (f", missing {missing}" if missing else ""),
                        "run the missing shards (or remove the folders of another shard count)")
    for name in found:
        folder = root / name
        try:
            status = json.loads((folder / MANIFEST_FILE).read_text()).get("status")
        except (OSError, ValueError):
            status = "no readable manifest"
        if status != "complete":
            raise DataError(folder / MANIFEST_FILE, 'a shard with status "complete"', str(status),
                            "rerun that shard (it resumes) before merging")
        for path in sorted(folder.rglob("*")):
            if path.is_file() and path.parent != folder and not path.name.endswith(".tmp"):
                target = out / path.relative_to(folder)
                if target.is_file() and os.path.samefile(path, target):
                    continue  # linked by an earlier merge
                ensure_dir(target.parent)
                tmp = target.with_name(f".{target.name}.{os.getpid()}.link.tmp")
                tmp.unlink(missing_ok=True)
                try:
                    os.link(path, tmp)
                except OSError:
                    shutil.copyfile(path, tmp)
                os.replace(tmp, target)
    return count
