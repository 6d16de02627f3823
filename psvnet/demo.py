"""``make demo`` (the quick profile) and ``make reproduce`` (the evidence run); ``python -m psvnet.demo``.

Quick profile (default): every stage of ``dvc.yaml`` -- the whole matrix, every stage kind -- on the
embedded synthetic data at the small sizes of ``params-quick.yaml`` (an overlay merged onto
``params.yaml``), in a fresh workspace (``demo/``, git-ignored) so the committed evidence in ``evals/``
and ``reports/`` is never touched. DVC expands the stages (matrix / foreach) and orders them
(:func:`dag_stages`); each stage's command then runs **in this one process** (:func:`run_command`), so
the demo pays one Python + torch start instead of one per stage, and no ``dvc.lock`` rewrite per stage
(together ~4 s a stage, measured: 9 of the evidence run's minutes). Each stage's output goes to
``demo/logs/<stage>.log``; one progress line per stage goes to stdout, and the seconds of each stage to
``demo/stage_times.csv`` (written when every stage succeeded). Its numbers are a smoke test.

Evidence run (``--evidence``): ``dvc repro`` of the repository itself (the demo profile of
``params.yaml``, whose outputs are the committed ``evals/`` and ``reports/``), with a progress line per
stage (``[k/N] stage, elapsed``) in front of DVC's own output.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import click
import yaml

from psvdata.io import write_text

QUICK_OVERLAY = "params-quick.yaml"
WORKSPACE = "demo"
CLIS = {"psvdata": "psvdata.cli:main", "psvnet": "psvnet.cli:main"}


def merge_overlay(base: dict[str, Any], overlay: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``overlay`` merged in: nested dicts merged key by key, every other value replaced (unlike
    :func:`psvdata.config.merge`, the flat merge of CLI flags over a section)."""
    out = dict(base)
    for key, value in overlay.items():
        nested = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = merge_overlay(out[key], value) if nested else value
    return out


def quick_params(project: Path, overlay: str | dict[str, Any] = QUICK_OVERLAY) -> dict[str, Any]:
    """The quick profile: ``project/params.yaml`` with the ``overlay`` (a file of ``project`` or a dict) merged in."""
    base = yaml.safe_load((project / "params.yaml").read_text())
    if isinstance(overlay, str):
        overlay = yaml.safe_load((project / overlay).read_text()) or {}
    return merge_overlay(base, overlay)


def make_workspace(project: Path, workspace: Path, params: dict[str, Any]) -> None:
    """A fresh ``workspace`` holding the project's ``dvc.yaml``, the given params and an SCM-less DVC repo
    (only for DVC's stage expansion; nothing is cached). An earlier workspace is removed first."""
    if workspace.exists():
        shutil.rmtree(workspace)
    workspace.mkdir(parents=True)
    shutil.copy2(project / "dvc.yaml", workspace / "dvc.yaml")
    text = yaml.safe_dump(params, sort_keys=False)
    if yaml.safe_load(text) != params:
        raise RuntimeError("the quick profile does not survive a YAML round trip (quote keys such as 'off')")
    (workspace / "params.yaml").write_text(text)
    from dvc.repo import Repo

    Repo.init(str(workspace), no_scm=True).close()


def dag_stages(workspace: Path) -> list[tuple[str, str, list[str]]]:
    """``(stage name, command, declared outputs)`` of every stage of ``workspace/dvc.yaml``, matrix and foreach
    expanded by DVC, dependencies first (ties broken by name, so the order is the same on every run)."""
    import networkx as nx
    from dvc.repo import Repo

    with Repo(str(workspace)) as repo:
        graph = repo.index.graph.reverse()  # DVC's edges point from a stage to the stages it depends on
        order = nx.lexicographical_topological_sort(graph, key=lambda stage: stage.addressing)
        return [(stage.addressing.rsplit(":", 1)[-1], " ".join(str(stage.cmd).split()),
                 [str(out.def_path) for out in stage.outs]) for stage in order if stage.cmd]


def run_command(command: str) -> int:
    """Run one stage's ``psvdata ...`` / ``psvnet ...`` command line in this process; its exit status."""
    argv = shlex.split(command)
    if not argv or argv[0] not in CLIS:
        raise ValueError(f"stage command {command!r}: expected it to start with one of {sorted(CLIS)}")
    module_name, attribute = CLIS[argv[0]].split(":")
    group = getattr(__import__(module_name, fromlist=[attribute]), attribute)
    try:
        group.main(args=argv[1:], prog_name=argv[0], standalone_mode=False)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    return 0


def run_quick(project: Path, workspace: Path, overlay: str | dict[str, Any] = QUICK_OVERLAY) -> int:
    """Build the workspace, run every stage in order; 0 when all succeed (stops at the first failure)."""
    t_start = time.perf_counter()
    make_workspace(project, workspace, quick_params(project, overlay))
    stages = dag_stages(workspace)
    logs = workspace / "logs"
    logs.mkdir()
    profile = f"params.yaml + {overlay}" if isinstance(overlay, str) else "params.yaml + an overlay"
    print(f"quick demo: {len(stages)} stages of dvc.yaml, profile {profile}, in {workspace}/ (logs in {logs}/)",
          flush=True)
    here = Path.cwd()
    os.chdir(workspace)
    times = ["stage,seconds"]
    try:
        for k, (name, command, outs) in enumerate(stages, 1):
            t0 = time.perf_counter()
            log_path = Path("logs") / f"{re.sub(r'[^A-Za-z0-9_.@-]', '_', name)}.log"
            with open(log_path, "w") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                print(f"$ {command}", flush=True)
                try:
                    status = run_command(command)
                except Exception:  # a stage's traceback goes to its log; the demo stops and names it
                    traceback.print_exc()
                    status = 1
            elapsed = time.perf_counter() - t0
            total = time.perf_counter() - t_start
            times.append(f"{name},{elapsed:.2f}")
            print(f"[{k:3d}/{len(stages)}] {name:<36s} {elapsed:6.1f} s  (total {total / 60:4.1f} min)", flush=True)
            missing = [out for out in outs if not Path(out).exists()]
            if status != 0 or missing:
                why = f"exit status {status}" if status != 0 else f"no declared output {', '.join(missing)}"
                print(f"error: stage {name} failed ({why}); its output: {workspace / log_path}", file=sys.stderr)
                return 1
    finally:
        os.chdir(here)
    total = time.perf_counter() - t_start
    write_text(workspace / "stage_times.csv", "\n".join(times + [f"total,{total:.2f}"]) + "\n")
    minutes = total / 60
    print(f"quick demo finished in {minutes:.1f} min: its report is {workspace}/reports/README.md, its figures "
          f"in {workspace}/reports/.")
    print("These numbers are a smoke test of every stage at toy sizes, not evidence. The committed evidence "
          "(README, reports/README.md, evals/) comes from `make reproduce` (`dvc repro` of params.yaml).")
    return 0


STAGE_LINE = re.compile(r"^(Running stage|Stage) '([^']+)'")
PROGRESS_LINE = re.compile(r"^\[\s*(\d+)/(\d+)\] (\S+)  \(total ([0-9.]+) min\)$")
EVIDENCE_TIMES = "reports/evidence_run_stage_times.csv"


def progress_times(lines: list[str], total_min: float) -> str:
    """CSV ``stage,ran,start_min,minutes`` from an evidence run's output ``lines`` (its ``[k/N] stage (total T
    min)`` lines; 0.1 min resolution; ``ran``: 0 where DVC found the stage up to date), the run's total last."""
    starts = [(m.group(3), float(m.group(4))) for m in map(PROGRESS_LINE.match, lines) if m]
    skipped = {m.group(2) for m in map(STAGE_LINE.match, lines) if m and m.group(1) == "Stage"}
    rows = ["stage,ran,start_min,minutes"]
    for k, (stage, start) in enumerate(starts):
        end = starts[k + 1][1] if k + 1 < len(starts) else total_min
        rows.append(f"{stage},{int(stage not in skipped)},{start:.1f},{end - start:.1f}")
    return "\n".join(rows + [f"total,,0.0,{total_min:.1f}"]) + "\n"


def run_evidence(project: Path, force: bool = False) -> int:
    """``dvc repro`` in ``project`` (``force``: every stage, up to date or not: the run timed in one piece), a
    ``[k/N] stage, elapsed`` line before each stage DVC runs or skips; the stage times go to
    :data:`EVIDENCE_TIMES` (:func:`progress_times`) when it succeeds."""
    t_start = time.perf_counter()
    from dvc.repo import Repo

    with Repo(str(project)) as repo:
        n = len(repo.index.stages)
    print(f"evidence run: dvc repro of {n} stages (params.yaml); "
          + ("every stage reruns (--force)" if force else "DVC skips the stages that are up to date"), flush=True)
    proc = subprocess.Popen(["dvc", "repro", *(["--force"] if force else [])], cwd=project, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, bufsize=1)
    seen: set[str] = set()
    printed: list[str] = []
    assert proc.stdout is not None
    for line in proc.stdout:
        match = STAGE_LINE.match(line)
        if match and match.group(2) not in seen:
            seen.add(match.group(2))
            total = time.perf_counter() - t_start
            printed.append(f"[{len(seen):3d}/{n}] {match.group(2)}  (total {total / 60:.1f} min)")
            print(printed[-1], flush=True)
        printed.append(line.rstrip("\n"))
        print(line, end="", flush=True)
    status = proc.wait()
    minutes = (time.perf_counter() - t_start) / 60
    if status == 0:
        write_text(project / EVIDENCE_TIMES, progress_times(printed, minutes))
    print(f"evidence run finished in {minutes:.1f} min (exit status {status}); its outputs: evals/, reports/ (start "
          f"with reports/README.md; stage times: {EVIDENCE_TIMES}); commit them with `dvc commit` + git.")
    return status


@click.command()
@click.option("--evidence", is_flag=True, help="the evidence run (dvc repro of params.yaml) instead of the quick demo")
@click.option("--workspace", type=click.Path(file_okay=False, path_type=Path), default=Path(WORKSPACE),
              show_default=True, help="quick demo: the folder it builds afresh and runs in")
@click.option("--overlay", default=QUICK_OVERLAY, show_default=True, help="quick demo: params overlay file")
@click.option("--force", is_flag=True, help="evidence run: rerun every stage, up to date or not")
def main(evidence: bool, workspace: Path, overlay: str, force: bool) -> None:
    """Run the quick demo (default) or the evidence run, from the project root."""
    project = Path.cwd()
    for name in ("dvc.yaml", "params.yaml") + (() if evidence else (overlay,)):
        if not (project / name).is_file():
            raise click.UsageError(f"{project / name}: not found; run this from the project root")
    sys.exit(run_evidence(project, force) if evidence else run_quick(project, workspace.resolve(), overlay))


if __name__ == "__main__":
    main()
