"""The quick demo runner (psvnet/demo.py): the overlay, DVC's stage order, in-process commands, failures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from psvnet import demo

PROJECT_ROOT = Path(__file__).resolve().parents[1]

MINI_DVC = {
    "stages": {
        # listed out of order on purpose: convert needs synth's output
        "convert": {"cmd": "psvdata convert indoor --root data/raw/indoor --out data/prepared/indoor --quiet",
                    "deps": ["data/raw/indoor"], "outs": ["data/prepared/indoor"]},
        "synth": {"cmd": "psvdata synth indoor --out data/raw/indoor --truth data/truth/indoor --quiet",
                  "params": ["synth.indoor"], "outs": ["data/raw/indoor", "data/truth/indoor"]},
    }
}
MINI_PARAMS = {"synth": {"indoor": {"frames": 4, "frames_per_sequence": 2, "width": 640, "height": 480, "seed": 3}},
               "convert": {"indoor": {"horizon_mask": False, "jobs": 1, "on_error": "fail"}}}
MINI_OVERLAY = {"synth": {"indoor": {"frames": 2, "width": 80, "height": 60}}}


def _project(root: Path, dvc: dict[str, Any] = MINI_DVC) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    (root / "dvc.yaml").write_text(yaml.safe_dump(dvc, sort_keys=False))
    (root / "params.yaml").write_text(yaml.safe_dump(MINI_PARAMS, sort_keys=False))
    (root / "params-quick.yaml").write_text(yaml.safe_dump(MINI_OVERLAY, sort_keys=False))
    return root


def _key_paths(tree: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    paths = []
    for key, value in tree.items():
        paths += _key_paths(value, prefix + (key,)) if isinstance(value, dict) else [prefix + (key,)]
    return paths


def test_merge_overlay_keeps_unnamed_keys_and_replaces_leaves() -> None:
    merged = demo.merge_overlay({"a": {"b": 1, "c": [1, 2]}, "d": 3}, {"a": {"c": [5]}, "e": 4})
    assert merged == {"a": {"b": 1, "c": [5]}, "d": 3, "e": 4}


def test_quick_overlay_names_only_keys_of_params_yaml() -> None:
    # a key of the overlay that params.yaml lacks is a typo the merge would silently add
    base = yaml.safe_load((PROJECT_ROOT / "params.yaml").read_text())
    overlay = yaml.safe_load((PROJECT_ROOT / demo.QUICK_OVERLAY).read_text())
    for path in _key_paths(overlay):
        node: Any = base
        for key in path:
            assert isinstance(node, dict) and key in node, f"{demo.QUICK_OVERLAY}: {'.'.join(path)} not in params.yaml"
            node = node[key]
    assert "off" in demo.quick_params(PROJECT_ROOT)["train"]  # the method key stays a string through YAML


def test_dag_stages_cover_the_whole_matrix_in_dependency_order(tmp_path: Path) -> None:
    workspace = tmp_path / "ws"
    demo.make_workspace(PROJECT_ROOT, workspace, demo.quick_params(PROJECT_ROOT))
    stages = demo.dag_stages(workspace)
    names = [name for name, _, _ in stages]
    n_matrix = 2 * 3 * 4 + 2 * 4  # train (dataset x method x labels) and train-ours (dataset x labels)
    assert sum(name.startswith(("train@", "train-ours@")) for name in names) == n_matrix
    assert len(names) == len(set(names)) and names[-1] == "report"
    assert names.index("synth@kitti") < names.index("convert@kitti") < names.index("train@kitti-psv-0")
    assert names.index("train@kitti-psv-0") < names.index("evaluate@kitti-psv-0")
    assert all(cmd.split()[0] in demo.CLIS for _, cmd, _ in stages)


def test_run_quick_runs_every_stage_in_order_and_writes_into_the_workspace(tmp_path: Path, capsys) -> None:
    project = _project(tmp_path / "project")
    workspace = tmp_path / "project" / "demo"
    assert demo.run_quick(project, workspace) == 0
    out = capsys.readouterr().out
    assert "[  1/2] synth" in out and "[  2/2] convert" in out and "smoke test" in out
    assert (workspace / "data" / "prepared" / "indoor" / "index.csv").is_file()
    assert not (project / "data").exists()  # nothing outside the workspace
    assert yaml.safe_load((workspace / "params.yaml").read_text())["synth"]["indoor"]["width"] == 80
    assert "$ psvdata synth indoor" in (workspace / "logs" / "synth.log").read_text()
    rows = [line.split(",") for line in (workspace / "stage_times.csv").read_text().splitlines()]
    assert [r[0] for r in rows] == ["stage", "synth", "convert", "total"]
    assert float(rows[-1][1]) >= float(rows[1][1]) + float(rows[2][1])
    assert Path.cwd() != workspace


def test_run_quick_stops_at_a_failing_stage_and_names_it(tmp_path: Path, capsys) -> None:
    dvc = {"stages": {**MINI_DVC["stages"],
                      "again": {"cmd": "psvdata convert indoor --root data/raw/missing --out data/prepared/again",
                                "deps": ["data/prepared/indoor"], "outs": ["data/prepared/again"]}}}
    project = _project(tmp_path / "project", dvc)
    assert demo.run_quick(project, project / "demo") == 1
    err = capsys.readouterr().err
    assert "stage again failed (exit status 2)" in err and "again.log" in err
    assert not (project / "demo" / "stage_times.csv").exists()  # no timing table for a run that failed
    assert "data/raw/missing" in (project / "demo" / "logs" / "again.log").read_text()


def test_run_quick_fails_on_a_declared_output_the_command_did_not_write(tmp_path: Path, capsys) -> None:
    dvc = {"stages": {"synth": {**MINI_DVC["stages"]["synth"],
                                "outs": ["data/raw/indoor", "data/raw/never_written"]}}}
    project = _project(tmp_path / "project", dvc)
    assert demo.run_quick(project, project / "demo") == 1
    assert "no declared output data/raw/never_written" in capsys.readouterr().err


def test_run_command_refuses_other_programs() -> None:
    with pytest.raises(ValueError, match="expected it to start with one of"):
        demo.run_command("python -c 'print(1)'")
    assert demo.run_command("psvdata --version") == 0
    assert demo.run_command("psvnet no-such-command") == 2


@pytest.mark.parametrize("force", [False, True])
def test_evidence_run_passes_force_and_prints_a_line_per_stage(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str], force: bool) -> None:
    """``make reproduce`` (``FORCE=1``: every stage reruns, the run timed in one piece) wraps ``dvc repro`` with a
    ``[k/N] stage`` line before each stage DVC names."""
    project = _project(tmp_path / "project")
    (project / ".dvc").mkdir()
    (project / ".dvc" / "config").write_text("[core]\n    no_scm = true\n")  # what `dvc init --no-scm` writes
    calls: list[list[str]] = []

    class FakeRepro:
        __class_getitem__ = classmethod(lambda cls, item: cls)  # DVC's own imports annotate with Popen[...]

        def __init__(self, args: list[str], **kw: Any) -> None:
            calls.append(args)
            self.stdout = iter(["Running stage 'synth':\n", "> psvdata synth\n", "Stage 'convert' didn't change\n"])

        def wait(self) -> int:
            return 0

    monkeypatch.setattr(demo.subprocess, "Popen", FakeRepro)
    assert demo.run_evidence(project, force) == 0
    assert calls == [["dvc", "repro", "--force"] if force else ["dvc", "repro"]]
    out = capsys.readouterr().out
    assert "[  1/2] synth" in out and "[  2/2] convert" in out and ("every stage reruns" in out) == force
    times = (project / demo.EVIDENCE_TIMES).read_text().splitlines()
    assert times[0] == "stage,ran,start_min,minutes" and [t.split(",")[:2] for t in times[1:3]] == [
        ["synth", "1"], ["convert", "0"]] and times[-1].startswith("total,,0.0,")


def test_progress_times_reads_the_stage_starts_of_an_evidence_runs_output() -> None:
    lines = ["evidence run: ...", "[  1/3] synth@kitti  (total 0.0 min)", "Running stage 'synth@kitti':", "x",
             "[  2/3] convert@kitti  (total 2.5 min)", "Stage 'convert@kitti' didn't change, skipping",
             "[  3/3] report  (total 2.6 min)", "Running stage 'report':"]
    assert demo.progress_times(lines, 4.0).splitlines() == [
        "stage,ran,start_min,minutes", "synth@kitti,1,0.0,2.5", "convert@kitti,0,2.5,0.1", "report,1,2.6,1.4",
        "total,,0.0,4.0"]
