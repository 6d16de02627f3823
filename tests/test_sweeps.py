"""Experiments the DVC way (docs/usage.md, section 6): every parameter a sweep changes is reachable with
``dvc exp run -S`` (declared by a stage of dvc.yaml, present in params.yaml), the documented targets and
plots exist, and the queue / show / plots-diff commands work end to end on a toy pipeline of the same
shape."""

from __future__ import annotations

import itertools
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

PROJECT = Path(__file__).resolve().parents[1]
SWEEPABLE = ("train.psv.sigma", "train.psv.lr1", "train.psv.lr2", "train.psv.kl_weight", "train.common.seed",
             "train.common.label_seed", "datasets.kitti.input_size", "prior.kitti.n", "convert.kitti.densify",
             "evaluate.threshold")
DOC_TARGET = "evaluate@kitti-psv-0"
DOC_PLOT = "evals/kitti/psv/labels_0/metrics_history.csv"


def _lookup(params: dict[str, Any], dotted: str) -> Any:
    value: Any = params
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            raise KeyError(dotted)
        value = value[part]
    return value


def _substitute(obj: Any, env: dict[str, Any]) -> Any:
    """``${item}``, ``${key}``, ``${item.x}`` in strings of a stage body."""
    if isinstance(obj, str):
        return re.sub(r"\$\{([\w.]+)\}", lambda m: str(_lookup(env, m.group(1))), obj)
    if isinstance(obj, list):
        return [_substitute(o, env) for o in obj]
    if isinstance(obj, dict):
        return {_substitute(k, env): _substitute(v, env) for k, v in obj.items()}
    return obj


def expanded_stages(dvc_yaml: dict[str, Any], params: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Stage name (``name@key``, ``name@a-b-c`` for a matrix) -> body with the templates filled in."""
    out = {}
    for name, stage in dvc_yaml["stages"].items():
        if "foreach" in stage:
            items = stage["foreach"]
            if isinstance(items, str):
                items = _lookup(params, items.strip("${}"))
            pairs = items.items() if isinstance(items, dict) else ((str(i), i) for i in items)
            for key, item in pairs:
                out[f"{name}@{key}"] = _substitute(stage["do"], {**params, "item": item, "key": key})
        elif "matrix" in stage:
            axes = stage["matrix"]
            body = {k: v for k, v in stage.items() if k != "matrix"}
            for combo in itertools.product(*axes.values()):
                item = dict(zip(axes, combo, strict=True))
                out[f"{name}@{'-'.join(map(str, combo))}"] = _substitute(body, {**params, "item": item})
        else:
            out[name] = stage
    return out


def _declared(stage: dict[str, Any]) -> list[str]:
    return [p for p in stage.get("params", []) if isinstance(p, str)]


def test_sweep_parameters_are_reachable_with_set_param() -> None:
    params = yaml.safe_load((PROJECT / "params.yaml").read_text())
    stages = expanded_stages(yaml.safe_load((PROJECT / "dvc.yaml").read_text()), params)
    declared = {p for s in stages.values() for p in _declared(s)}
    for key in SWEEPABLE:
        _lookup(params, key)  # KeyError: not in params.yaml
        assert any(key == d or key.startswith(d + ".") for d in declared), f"{key}: no stage declares it"
    assert DOC_TARGET in stages
    plots = [next(iter(p)) if isinstance(p, dict) else p for p in stages[DOC_TARGET].get("plots", [])]
    assert DOC_PLOT in plots
    assert "train.psv" in _declared(stages["train@kitti-psv-0"])


def _dvc(cwd: Path, *args: str) -> str:
    exe = Path(sys.executable).with_name("dvc")
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@example.org", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@example.org", "PATH": f"{exe.parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    done = subprocess.run([str(exe), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"dvc {' '.join(args)}:\n{done.stdout}\n{done.stderr}"
    return done.stdout


TOY_TRAIN = """\
import json, pathlib, yaml
sigma = yaml.safe_load(open("params.yaml"))["train"]["psv"]["sigma"]
run = pathlib.Path("runs/toy"); run.mkdir(parents=True, exist_ok=True)
(run / "history.csv").write_text("step,val_iou\\n" + "".join(f"{s},{s * (1 - abs(sigma - 0.4)) / 3:.4f}\\n"
                                                            for s in (1, 2, 3)))
"""
TOY_EVALUATE = """\
import json, pathlib, shutil
out = pathlib.Path("evals/toy"); out.mkdir(parents=True, exist_ok=True)
shutil.copy("runs/toy/history.csv", out / "metrics_history.csv")
last = float(open("runs/toy/history.csv").read().split()[-1].split(",")[1])
(out / "metrics.json").write_text(json.dumps({"per_image": {"iou": {"mean": last}}}))
"""
TOY_DVC = {"stages": {
    "train": {"cmd": "python train.py", "deps": ["train.py"], "params": ["train.psv"], "outs": ["runs/toy"]},
    "evaluate": {"cmd": "python evaluate.py", "deps": ["evaluate.py", "runs/toy"],
                 "metrics": [{"evals/toy/metrics.json": {"cache": False}}],
                 "plots": [{"evals/toy/metrics_history.csv": {"cache": False, "x": "step", "y": "val_iou"}}]},
}}


@pytest.mark.slow
def test_queued_sweep_show_and_plots_diff_on_a_toy_pipeline(tmp_path: Path) -> None:
    repo = tmp_path / "toy"
    repo.mkdir()
    (repo / "train.py").write_text(TOY_TRAIN)
    (repo / "evaluate.py").write_text(TOY_EVALUATE)
    (repo / "params.yaml").write_text(yaml.safe_dump({"train": {"psv": {"sigma": 0.5, "lr1": 0.003}}}))
    (repo / "dvc.yaml").write_text(yaml.safe_dump(TOY_DVC, sort_keys=False))
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    _dvc(repo, "init", "-q")
    subprocess.run(["git", "add", "-A"], cwd=repo, check=True)
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-qm", "toy"], cwd=repo,
                   check=True)
    for sigma in ("0.3", "0.7"):
        _dvc(repo, "exp", "run", "--queue", "-n", f"sigma-{sigma}", "-S", f"train.psv.sigma={sigma}", "evaluate")
    _dvc(repo, "queue", "start")
    try:
        for sigma in ("0.3", "0.7"):
            _dvc(repo, "queue", "logs", "--follow", f"sigma-{sigma}")  # returns when that experiment is done
        show = json.loads(_dvc(repo, "exp", "show", "--json"))
    finally:
        _dvc(repo, "queue", "stop")
    runs = {}
    for baseline in show:
        for exp in baseline.get("experiments") or []:
            data = exp["revs"][0]["data"]
            sigma = data["params"]["params.yaml"]["data"]["train"]["psv"]["sigma"]
            runs[exp["name"]] = (sigma, data["metrics"]["evals/toy/metrics.json"]["data"]["per_image"]["iou"]["mean"])
    assert runs == {"sigma-0.3": (0.3, pytest.approx(0.9)), "sigma-0.7": (0.7, pytest.approx(0.7))}
    table = _dvc(repo, "exp", "show", "--only-changed", "--md")
    assert "sigma-0.3" in table and "train.psv.sigma" in table and "train.psv.lr1" not in table
    plots = json.loads(_dvc(repo, "plots", "diff", "sigma-0.3", "sigma-0.7", "--json", "--targets",
                            "evals/toy/metrics_history.csv"))
    (panel,) = plots["data"]["evals/toy/metrics_history.csv"]  # one figure, both curves overlaid
    assert panel["revisions"] == ["sigma-0.3", "sigma-0.7"]
    assert sorted((v["rev"], v["step"]) for v in panel["content"]["data"]["values"]) == [
        (rev, str(step)) for rev in ("sigma-0.3", "sigma-0.7") for step in (1, 2, 3)]
