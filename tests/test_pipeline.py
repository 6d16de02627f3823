"""End to end: every stage of dvc.yaml on a toy profile, then a real ``dvc repro`` of a part of it.

1. The quick demo's runner (:func:`psvnet.demo.run_quick`) runs all stages of ``dvc.yaml`` -- the whole matrix,
   every stage kind (synth -> convert -> prior -> train matrix -> evaluate / cross-evaluate / ablation /
   evaluate-indoor -> seeds -> speed -> plan -> routes -> report) -- in this process, in DVC's order, at the toy
   sizes of :data:`OVERRIDES`, checking that every stage writes the outputs it declares.
2. ``dvc repro`` itself (a subprocess, with the project's sources copied into the workspace: the stages depend
   on them) runs one path through the DAG (:data:`REPRO_TARGETS`: synth -> convert -> prior -> train -> evaluate
   of KITTI, PSV-Net at 0 %), twice: the second run must have nothing left to do.

The tests then check the report's outputs (read from dvc.yaml, so they follow the pipeline), the planner's
route, every evaluation's metrics and the deployment routes.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from psvnet.demo import run_quick

PROJECT_ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DVC = BIN / "dvc"
TIMEOUT_S = 900  # for each dvc subprocess

DATASETS = ("kitti", "cityscapes")
METHODS = ("psv", "sne", "off", "psvx")  # psvx: "PSV-Net, ours"
LABELS = (0, 1, 30, 100)
REPRO_TARGETS = ("evaluate@kitti-psv-0", "evaluate-prior@kitti")

# The shrunken profile, merged into the real params.yaml (nested dicts are merged, everything else replaced).
OVERRIDES: dict[str, Any] = {
    "synth": {
        "kitti": {"width": 310, "height": 94, "frames": 2, "test_frames": 1, "categories": ["um", "umm"], "jobs": 1},
        "cityscapes": {"width": 128, "height": 64, "frames": 3, "val_frames": 2, "jobs": 1},
        "orfd": {"width": 160, "height": 90, "frames": 1, "val_frames": 1, "test_frames": 2,
                 "frames_per_sequence": 2, "jobs": 1},
        "indoor": {"width": 80, "height": 60, "frames": 2, "frames_per_sequence": 2, "jobs": 1},
    },
    "convert": {
        "kitti": {"test_fraction": 0.5, "jobs": 1},
        "cityscapes": {"jobs": 1},
        "orfd": {"jobs": 1},
        "indoor": {"jobs": 1},
    },
    "prior": {"kitti": {"n": 2}, "cityscapes": {"n": 2}, "indoor": {"size": [24, 32]}},
    "datasets": {
        "kitti": {"input_size": [32, 96], "psv": {"vertices": 8}},
        "cityscapes": {"input_size": [32, 64], "psv": {"vertices": 8}},
        "indoor": {"input_size": [24, 32], "psv": {"vertices": 8}},
        "route_outdoor": {"input_size": [24, 78], "steps": 2, "psv": {"vertices": 8}},
    },
    "train": {
        "common": {"steps": 6, "batch_size": 2, "monitor_frames": 1, "val_every": 3},
        "psv": {"net1_base": 4, "net1_levels": 2, "net2_base": 4, "gcn_hidden": 16, "gcn_blocks": 1,
                "freeze_net1_at": 0.5},
        "off": {"embed_dim": 32},
    },
    "evaluate": {"examples": 1},
    "seeds": {"seeds": "0,1"},
    "report": {"qualitative_frames": 1, "indoor_frames": 1},
    "speed": {"repeats": 1, "size": "32x96", "variants": "demo"},
    # the short route of tests/test_planner_route.py (reaches its goal without a collision)
    "planner": {"route": {"image_size": [94, 310], "straight_m": 12.0, "bend_deg": 20.0, "bend_length_m": 16.0,
                          "n_obstacles": 2, "max_steps": 30, "seed": 3,
                          # the deployment stages (route-*): one short test route and one training route a world
                          "outdoor": {"image_size": [32, 104], "straight_m": 6.0, "bend_length_m": 6.0,
                                      "max_steps": 3, "seeds": [0], "train_seeds": [100]},
                          "indoor": {"image_size": [24, 32], "straight_m": 2.0, "bend_length_m": 1.5,
                                     "max_steps": 3, "seeds": [0], "train_seeds": [100]}}},
}


def _dvc_deps(stages: dict[str, Any]) -> set[str]:
    """Top-level folders / files of the source trees the stages depend on (psvdata/..., psvnet/...); the
    pipeline's own outputs (data, runs, evals, reports) are not copied: the repro makes them."""
    roots = set()
    for stage in stages.values():
        body = stage.get("do", stage)
        for dep in body.get("deps", []):
            top = dep.split("/")[0]
            if "$" not in top and (PROJECT_ROOT / top).exists() and top not in ("data", "runs", "evals", "reports"):
                roots.add(top)
    return roots


def _run(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Run a command in its own process group; on timeout the whole group (dvc and its stage) is killed."""
    proc = subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        stderr += f"\n[killed after {TIMEOUT_S} s]"
    return subprocess.CompletedProcess(args, proc.returncode, stdout, stderr)


def _tail(proc: subprocess.CompletedProcess[str], n: int = 6000) -> str:
    return f"rc={proc.returncode}\n--- stdout ---\n{proc.stdout[-n:]}\n--- stderr ---\n{proc.stderr[-n:]}"


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """Every stage in process, then ``dvc repro`` of :data:`REPRO_TARGETS` twice, in one temporary workspace.

    The workspace is removed afterwards: its runs (SNE-RoadSeg checkpoints of ~230 MB each) take GBs.
    """
    if not DVC.is_file():
        pytest.skip(f"dvc not found next to {sys.executable} (expected {DVC}); install the project's dependencies")
    root = tmp_path_factory.mktemp("pipeline") / "workspace"
    try:
        t0 = time.perf_counter()
        status = run_quick(PROJECT_ROOT, root, OVERRIDES)
        quick_s = time.perf_counter() - t0
        logs = sorted((root / "logs").glob("*.log"), key=lambda p: p.stat().st_mtime)
        assert status == 0, f"a stage failed; its log:\n{logs[-1].read_text()[-6000:] if logs else ''}"
        dvc_yaml = yaml.safe_load((root / "dvc.yaml").read_text())
        for top in sorted(_dvc_deps(dvc_yaml["stages"])):
            source = PROJECT_ROOT / top
            if source.is_dir():
                shutil.copytree(source, root / top, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            else:
                shutil.copy2(source, root / top)
        env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", "DVC_NO_ANALYTICS": "1"}
        shutil.copy2(PROJECT_ROOT / ".dvc" / "config", root / ".dvc" / "config")
        # the workspace is no git repository (no_scm); hardlinked cache: outputs are not copied into .dvc/cache
        for key, value in (("core.analytics", "false"), ("core.no_scm", "true"), ("cache.type", "hardlink,copy")):
            config = _run([str(DVC), "config", key, value], root, env)
            assert config.returncode == 0, _tail(config)
        first = _run([str(DVC), "repro", *REPRO_TARGETS], root, env)
        assert first.returncode == 0, f"dvc repro failed\n{_tail(first)}"
        t0 = time.perf_counter()
        second = _run([str(DVC), "repro", *REPRO_TARGETS], root, env)
        second_s = time.perf_counter() - t0
        print(f"\nevery stage in process: {quick_s:.1f} s; second dvc repro (up to date): {second_s:.1f} s")
        yield {"root": root, "dvc": dvc_yaml, "first": first, "second": second, "second_s": second_s}
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _per_image_iou(path: Path) -> float:
    assert path.is_file(), f"missing {path}"
    metrics = json.loads(path.read_text())
    value = metrics["per_image"]["iou"]["mean"]
    assert isinstance(value, (int, float)) and not isinstance(value, bool), f"{path}: iou mean {value!r}"
    assert math.isfinite(value) and 0.0 <= value <= 1.0, f"{path}: iou mean {value!r}"
    return float(value)


@pytest.mark.slow
def test_report_outputs_exist(pipeline: dict[str, Any]) -> None:
    root = pipeline["root"]
    outs = pipeline["dvc"]["stages"]["report"]["outs"]
    names = [next(iter(out)) if isinstance(out, dict) else out for out in outs]
    assert len(names) >= 10
    for name in names:
        path = root / name
        assert path.is_file() and path.stat().st_size > 0, f"report output {name} missing or empty"


@pytest.mark.slow
def test_planner_route_reaches_its_goal(pipeline: dict[str, Any]) -> None:
    planner = pipeline["root"] / "reports" / "planner"
    for name in ("route.gif", "route.csv", "route.json"):
        assert (planner / name).is_file() and (planner / name).stat().st_size > 0, f"missing reports/planner/{name}"
    summary = json.loads((planner / "route.json").read_text())
    assert summary["status"] == "reached" and summary["collisions"] == 0, summary


@pytest.mark.slow
def test_deployment_routes_were_driven(pipeline: dict[str, Any]) -> None:
    # route-frames -> route-convert -> route-train (0 % labels) -> route-exact / route-predicted, each world
    for world in ("outdoor", "indoor"):
        assert (pipeline["root"] / "runs" / f"route_{world}" / "psv" / "labels_0" / "model.pt").is_file()
        assert (pipeline["root"] / "runs" / f"route_{world}" / "psvx" / "labels_0" / "model.pt").is_file()
        for masks in ("exact", "predicted", "predicted_ours"):
            route = pipeline["root"] / "reports" / "planner_route" / world / masks / "seed_0" / "route.json"
            summary = json.loads(route.read_text())
            assert summary["world"] == world and summary["frames"] >= 1, (world, masks, summary)
            assert summary["mask_source"] == ("truth" if masks == "exact" else "predicted"), summary


@pytest.mark.slow
def test_every_evaluation_has_metrics(pipeline: dict[str, Any]) -> None:
    evals = pipeline["root"] / "evals"
    paths = [evals / d / m / f"labels_{n}" / "metrics.json" for d in DATASETS for m in METHODS for n in LABELS]
    paths += [evals / "kitti_to_orfd" / m / f"labels_{n}" / "metrics.json" for m in METHODS for n in LABELS]
    paths += [evals / d / f"{m}_net1" / "labels_0" / "metrics.json" for d in DATASETS for m in ("psv", "psvx")]
    paths += [evals / d / f"psv_{h}" / "labels_0" / "metrics.json" for d in DATASETS for h in ("init", "geometric",
                                                                                             "barrier")]
    assert len(paths) == len(DATASETS) * (len(METHODS) * len(LABELS) + 2 + 3) + len(METHODS) * len(LABELS)
    for path in paths:
        _per_image_iou(path)
    assert (evals / "indoor" / "psv" / "labels_0" / "metrics.json").is_file()
    for dataset in DATASETS:  # the seeds stage: both PSV-Net rows under 2 seeds, with intervals
        seeds = json.loads((evals / "seeds" / f"{dataset}.json").read_text())
        assert seeds["seeds"] == [0, 1] and set(seeds["methods"]) == {"psv", "psvx"} and seeds["comparisons"]
    assert (evals / "speed.json").is_file()


@pytest.mark.slow
def test_readme_and_summary(pipeline: dict[str, Any]) -> None:
    reports = pipeline["root"] / "reports"
    readme = (reports / "README.md").read_text()
    assert "synthetic" in readme
    summary = json.loads((reports / "summary.json").read_text())
    assert summary["data_source"] == "synthetic"
    assert summary["missing"] == [], f"missing runs: {summary['missing']}"
    assert summary["n_evaluations"] >= len(DATASETS) * len(METHODS) * len(LABELS) + len(METHODS) * len(LABELS)


@pytest.mark.slow
def test_second_repro_is_up_to_date(pipeline: dict[str, Any]) -> None:
    second = pipeline["second"]
    assert second.returncode == 0, _tail(second)
    output = (second.stdout + second.stderr).lower()
    assert "up to date" in output or "nothing to reproduce" in output, _tail(second)
    assert "running stage" not in output, _tail(second)
    first = pipeline["first"].stdout + pipeline["first"].stderr
    for stage in ("synth@kitti", "convert@kitti", "prior@kitti", "train@kitti-psv-0", *REPRO_TARGETS):
        assert f"Running stage '{stage}'" in first, _tail(pipeline["first"])
    assert pipeline["second_s"] < 60, f"second dvc repro took {pipeline['second_s']:.1f} s"
