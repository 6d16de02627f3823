"""``psvdata check``: validate a raw tree before a long conversion.

Uses the reader and the convert config of the dataset (so it checks exactly what ``psvdata convert``
would read): counts per raw split and category (KITTI category, Cityscapes city, ORFD / INDOOR
sequence), missing partners (an image without its calib, scan, depth or GT), partner files without
an image, and every file of every frame read and validated as conversion would (unreadable or
truncated files, size mismatches, bad scans, empty depth), without computing normals.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from psvdata.convert.registry import compute_frame, make_config, make_reader, plan, required_files
from psvdata.errors import DataError


@dataclass(frozen=True)
class Problem:
    """One thing wrong: ``kind`` (``layout``, ``missing``, ``orphan``, ``size mismatch``, ``bad file``)."""

    kind: str
    path: str
    message: str


@dataclass
class CheckReport:
    """Result of :func:`check_raw`: frame counts by (raw split, group) and the problems found."""

    dataset: str
    root: Path
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def frames(self) -> int:
        return sum(sum(c.values()) for c in self.counts.values())

    def format(self) -> str:
        """A readable multi-line report ending with one OK / FAILED line."""
        lines = [f"psvdata check {self.dataset} {self.root}"]
        for split, groups in self.counts.items():
            for group, n in groups.items():
                lines.append(f"  {split}/{group or '-'}: {n} frames")
        if self.problems:
            kinds = Counter(p.kind for p in self.problems)
            lines.append(f"  problems ({', '.join(f'{n} {k}' for k, n in sorted(kinds.items()))}):")
            lines += [f"    [{p.kind}] {p.message}" for p in self.problems]
            lines.append(f"FAILED: {len(self.problems)} problems in {self.frames} frames")
        else:
            lines.append(f"OK: {self.frames} frames, no problems")
        return "\n".join(lines)


def _kind(exc: DataError) -> str:
    return "size mismatch" if "the image's size" in exc.expected else "bad file"


def check_raw(dataset: str, root: str | Path, config: Any = None, *, progress: bool = True) -> CheckReport:
    """Validate the raw tree ``root`` of ``dataset`` as ``psvdata convert`` with ``config`` would read it.

    Args:
        config: the dataset's convert config (None: defaults); decides categories, depth source, etc.
    Returns:
        A :class:`CheckReport` (``ok`` is False when anything is wrong, including a wrong layout).
    """
    config = make_config(dataset) if config is None else config
    report = CheckReport(dataset, Path(root))
    try:
        reader = make_reader(dataset, root, config)
    except DataError as exc:
        report.problems.append(Problem("layout", str(exc.path), str(exc)))
        return report
    jobs = plan(dataset, reader, config)
    if not jobs:
        report.problems.append(Problem("layout", str(root), f"{root}: no {dataset} frames found "
                                       "(check the layout and the category / city filters)"))
    raw_splits = []
    for job in jobs:
        group = job.frame.category or job.frame.sequence
        split = report.counts.setdefault(job.frame.split, {})
        split[group] = split.get(group, 0) + 1
        if job.frame.split not in raw_splits:
            raw_splits.append(job.frame.split)
    for split in raw_splits:
        report.problems += [Problem("orphan", str(p), f"{p}: has no matching image") for p in reader.orphans(split)]
    for job in tqdm(jobs, desc=f"check {dataset}", unit="frame", disable=not progress):
        missing = {role: p for role, p in required_files(dataset, job, config).items() if not p.is_file()}
        for role, path in missing.items():
            report.problems.append(Problem("missing", str(path), f"{job.frame.image_path}: no {role} ({path})"))
        if missing:
            continue
        try:
            compute_frame(dataset, job, config, with_normals=False)
        except DataError as exc:
            report.problems.append(Problem(_kind(exc), str(exc.path), str(exc)))
    return report
