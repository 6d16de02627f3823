"""Fault injection on the ``psvnet`` commands and the remaining ``psvdata`` ones (issue 16): every user error is
one line naming the file, exit code 2, no traceback and no output written; a head a method does not have
and a dataset the prepared folder was not converted from are errors; ``--params`` given and missing is an
error; ``--device cuda`` without CUDA says so."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from test_evaluate_fixture import register_fake, write_checkpoint, write_prepared

from psvdata.cli import main as psvdata_main
from psvdata.io import write_json, write_png
from psvdata.layout import INDEX_FILE, MANIFEST_FILE
from psvnet.cli import main as psvnet_main

CUDA = torch.cuda.is_available()


def assert_clean(result, *named: str) -> None:
    """Exit code 2, no traceback, every string of ``named`` in the output."""
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    for text in named:
        assert text in result.output, (text, result.output)


@pytest.fixture
def evaluation(tmp_path: Path, monkeypatch) -> dict[str, Path]:
    """A prepared KITTI-like folder and an SNE-RoadSeg checkpoint (the fake method registered as ``sne``)."""
    register_fake(monkeypatch, ("sne",))
    prepared = write_prepared(tmp_path / "prep", n_test=2)
    write_json(prepared / MANIFEST_FILE, {"dataset": "kitti", "status": "complete", "counts": {"test": 2}})
    return {"prepared": prepared, "ckpt": write_checkpoint(tmp_path / "model.pt", method="sne"),
            "out": tmp_path / "metrics.json", "tmp": tmp_path}


def _truncate(path: Path) -> Path:
    path.write_bytes(path.read_bytes()[:100])
    return path


def _random(path: Path) -> Path:
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return path


def _other_dataset(e: dict[str, Path]) -> Path:
    write_json(e["prepared"] / MANIFEST_FILE, {"dataset": "cityscapes", "status": "complete"})
    return e["prepared"] / MANIFEST_FILE


def _failed_conversion(e: dict[str, Path]) -> Path:
    write_json(e["prepared"] / MANIFEST_FILE, {"dataset": "kitti", "status": "failed"})
    return e["prepared"] / MANIFEST_FILE


def _no_index(e: dict[str, Path]) -> Path:
    (e["prepared"] / INDEX_FILE).unlink()
    return e["prepared"] / INDEX_FILE


def _no_label(e: dict[str, Path]) -> Path:
    label = e["prepared"] / "test/label/f_000001.png"
    label.unlink()
    return label


# fault -> (break the inputs, returning the file the message must name; extra arguments; expected text)
EVALUATE: dict[str, tuple[Callable[[dict[str, Path]], Path], list[str], str]] = {
    "sne --head net1": (lambda e: e["ckpt"], ["--head", "net1"], "a head of method 'sne': none"),
    "sne --head prior": (lambda e: e["ckpt"], ["--head", "prior"], "a head of method 'sne': none"),
    "cityscapes folder as kitti": (_other_dataset, [], "dataset 'cityscapes'"),
    "failed conversion": (_failed_conversion, [], "status 'failed'"),
    "no index": (_no_index, [], "no index file"),
    "missing split": (lambda e: e["prepared"] / INDEX_FILE, ["--split", "val"], "frames in split 'val'"),
    "label deleted": (_no_label, [], "no such file"),
    "truncated checkpoint": (lambda e: _truncate(e["ckpt"]), [], "a file torch cannot load"),
    "random checkpoint": (lambda e: _random(e["ckpt"]), [], "a file torch cannot load"),
    "missing checkpoint": (lambda e: e["tmp"] / "model.pt.gone", [], "no such file"),
    "missing --params": (lambda e: e["tmp"] / "params.yml", [], "expected an existing parameters file"),
}


@pytest.mark.parametrize("fault", sorted(EVALUATE))
def test_evaluate_user_errors(evaluation: dict[str, Path], fault: str) -> None:
    breaks, extra, text = EVALUATE[fault]
    named = breaks(evaluation)
    ckpt = named if fault == "missing checkpoint" else evaluation["ckpt"]
    params = named if fault == "missing --params" else _empty(evaluation["tmp"])
    result = CliRunner().invoke(psvnet_main, [
        "evaluate", "--checkpoint", str(ckpt), "--prepared", str(evaluation["prepared"]), "--dataset", "kitti",
        "--out", str(evaluation["out"]), "--params", str(params), *extra])
    assert_clean(result, str(named), text)
    assert not evaluation["out"].exists() and not list(evaluation["tmp"].glob("metrics*"))


def test_evaluate_runs_and_rejects_an_unknown_dataset(evaluation: dict[str, Path]) -> None:
    args = ["evaluate", "--checkpoint", str(evaluation["ckpt"]), "--prepared", str(evaluation["prepared"]),
            "--out", str(evaluation["out"]), "--params", str(_empty(evaluation["tmp"]))]
    assert_clean(CliRunner().invoke(psvnet_main, [*args, "--dataset", "bogus"]), "'bogus' is not one of")
    ok = CliRunner().invoke(psvnet_main, [*args, "--dataset", "kitti"])
    assert ok.exit_code == 0, ok.output
    assert json.loads(evaluation["out"].read_text())["head"] is None


@pytest.mark.skipif(CUDA, reason="CUDA is available here")
@pytest.mark.parametrize("command", ["evaluate", "predict"])
def test_device_cuda_without_cuda(evaluation: dict[str, Path], command: str) -> None:
    common = ["--checkpoint", str(evaluation["ckpt"]), "--device", "cuda"]
    if command == "evaluate":
        args = [*common, "--prepared", str(evaluation["prepared"]), "--dataset", "kitti", "--out",
                str(evaluation["out"]), "--params", str(_empty(evaluation["tmp"]))]
    else:
        args = [*common, "--input", str(evaluation["prepared"]), "--out", str(evaluation["tmp"] / "pred")]
    assert_clean(CliRunner().invoke(psvnet_main, [command, *args]), "--device cuda", "without CUDA")
    assert not evaluation["out"].exists() and not (evaluation["tmp"] / "pred").exists()


def test_predict_head_the_method_lacks(evaluation: dict[str, Path]) -> None:
    out = evaluation["tmp"] / "pred"
    result = CliRunner().invoke(psvnet_main, ["predict", "--checkpoint", str(evaluation["ckpt"]), "--input",
                                              str(evaluation["prepared"]), "--out", str(out), "--head", "net1"])
    assert_clean(result, str(evaluation["ckpt"]), "a head of method 'sne'")
    assert not out.exists()


def test_plan_bad_mask_and_calib(tmp_path: Path) -> None:
    mask = tmp_path / "mask.png"
    write_png(mask, np.full((20, 40), 255, np.uint8))
    _truncate(mask)
    out = tmp_path / "out"
    base = ["plan", "--out", str(out), "--params", str(_empty(tmp_path))]
    assert_clean(CliRunner().invoke(psvnet_main, [*base, "--mask", str(mask)]), str(mask), "complete PNG")
    write_png(mask, np.full((20, 40), 255, np.uint8))
    calib = tmp_path / "calib.json"
    calib.write_text('{"K": [[NaN, 0, 20], [0, 30, 10], [0, 0, 1]], "camera_height_m": 1.6}')
    result = CliRunner().invoke(psvnet_main, [*base, "--mask", str(mask), "--calib", str(calib)])
    assert_clean(result, str(calib), "finite numbers for K")
    calib.write_text('{"K": [[30, 0, 20], [0, 30, 10], [0, 0, 1]], "camera_height_m": Infinity}')
    result = CliRunner().invoke(psvnet_main, [*base, "--mask", str(mask), "--calib", str(calib)])
    assert_clean(result, str(calib), "camera_height_m")
    calib.write_text('{"K": [["a", 0, 20], [0, 30, 10], [0, 0, 1]]}')
    result = CliRunner().invoke(psvnet_main, [*base, "--mask", str(mask), "--calib", str(calib)])
    assert_clean(result, str(calib), "numbers (or matrices of numbers)")
    calib.write_text('{"K": [[30, 0, 20], [0, 30, 10], [0, 0, 1]], "camera_height_m": -1.0}')
    result = CliRunner().invoke(psvnet_main, [*base, "--mask", str(mask), "--calib", str(calib)])
    assert_clean(result, "camera height must be > 0")
    assert not out.exists()


MISSING_PARAMS = {
    "psvnet plan": (psvnet_main, ["plan", "--route", "--out", "{tmp}/o"]),
    "psvnet report": (psvnet_main, ["report", "--runs", "{tmp}", "--out", "{tmp}/o"]),
    "psvdata synth": (psvdata_main, ["synth", "kitti", "--out", "{tmp}/o"]),
    "psvdata convert": (psvdata_main, ["convert", "kitti", "--root", "{tmp}", "--out", "{tmp}/o"]),
    "psvdata check": (psvdata_main, ["check", "kitti", "{tmp}"]),
    "psvdata prior": (psvdata_main, ["prior", "--dataset", "kitti", "--prepared", "{tmp}"]),
}


@pytest.mark.parametrize("command", sorted(MISSING_PARAMS))
def test_missing_params_file_is_an_error(tmp_path: Path, command: str) -> None:
    main, args = MISSING_PARAMS[command]
    missing = tmp_path / "paramz.yaml"
    result = CliRunner().invoke(main, [*(a.format(tmp=tmp_path) for a in args), "--params", str(missing)])
    assert_clean(result, str(missing), "expected an existing parameters file")
    assert not (tmp_path / "o").exists()


def test_defaults_outside_the_repository_are_stated(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # no params.yaml here
    result = CliRunner().invoke(psvdata_main, ["check", "indoor", str(tmp_path / "none"), "--quiet"])
    assert result.exit_code == 1 and "parameters: built-in defaults for convert.indoor" in result.output


def test_indoor_prior_outside_the_repository_is_parametric(tmp_path: Path, monkeypatch) -> None:
    prepared = write_prepared(tmp_path / "indoor", n_test=2, labelled=False, split="train")
    monkeypatch.chdir(tmp_path)  # no params.yaml here: the built-in defaults, as params.yaml's prior.indoor
    result = CliRunner().invoke(psvdata_main, ["prior", "--dataset", "indoor", "--prepared", str(prepared)])
    assert result.exit_code == 0, result.output
    assert "built-in defaults for prior.indoor" in result.output and "96x128 from parametric" in result.output


def test_report_and_synth_outputs(tmp_path: Path) -> None:
    result = CliRunner().invoke(psvnet_main, ["report", "--runs", str(tmp_path / "nowhere"), "--out",
                                              str(tmp_path / "o"), "--params", str(_empty(tmp_path))])
    assert_clean(result, str(tmp_path / "nowhere"), "no such path")
    result = CliRunner().invoke(psvnet_main, ["report", "--runs", str(tmp_path), "--out", str(tmp_path / "o"),
                                              "--dataflow-prepared", str(tmp_path)])
    assert_clean(result, "needs both --dataflow-checkpoint and --dataflow-prepared")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = CliRunner().invoke(psvdata_main, ["synth", "indoor", "--out", str(blocker), "--frames", "1",
                                               "--width", "32", "--height", "24", "--quiet",
                                               "--params", str(_empty(tmp_path))])
    assert_clean(result, str(blocker), "is a file")
    assert blocker.read_text() == "x"


def _empty(folder: Path) -> Path:
    """An empty parameters file: the built-in defaults."""
    path = folder / "empty.yaml"
    path.write_text("")
    return path


# every command of both CLIs with an input that does not exist: the message names it (issue 14 item 4)
NOWHERE = {
    "psvnet train": ["--prepared", "{x}", "--dataset", "kitti", "--method", "sne", "--labels", "100%", "--out", "{o}"],
    "psvnet predict": ["--checkpoint", "{x}", "--input", "{tmp}", "--out", "{o}"],
    "psvnet evaluate": ["--checkpoint", "{x}", "--prepared", "{tmp}", "--dataset", "kitti", "--out", "{o}/m.json"],
    "psvnet report": ["--runs", "{x}", "--out", "{o}"],
    "psvnet plan": ["--mask", "{x}", "--out", "{o}"],
    "psvnet bench": ["--params", "{x}", "--no-naive"],
    "psvnet export": ["onnx", "--checkpoint", "{x}", "--out", "{o}/e2.onnx"],
    "psvnet info": ["{x}"],
    "psvnet departures": ["--dataset", "kitti", "--out", "{o}/d.md", "--runs", "{o}", "--params", "{x}"],
    "psvnet seeds": ["--dataset", "kitti", "--out", "{o}/s.json", "--runs", "{o}", "--params", "{x}"],
    "psvnet tune": ["--dataset", "kitti", "--out", "{o}/t.json", "--runs", "{o}", "--params", "{x}"],
    "psvdata synth": ["kitti", "--out", "{o}", "--params", "{x}"],
    "psvdata convert": ["kitti", "--root", "{x}", "--out", "{o}"],
    "psvdata check": ["kitti", "{tmp}", "--params", "{x}"],
    "psvdata prior": ["--dataset", "kitti", "--prepared", "{x}", "--out", "{o}/p.npy"],
    "psvdata bench": ["--params", "{x}"],
    "psvdata fidelity": ["--prepared", "x={x}", "--out", "{o}/f.json"],
}


def test_every_command_names_a_missing_input(tmp_path: Path) -> None:
    from psvdata.cli import COMMANDS as PSVDATA_COMMANDS
    from psvnet.cli import COMMANDS as PSVNET_COMMANDS

    commands = {f"psvnet {c}" for c in PSVNET_COMMANDS} | {f"psvdata {c}" for c in PSVDATA_COMMANDS}
    assert commands == set(NOWHERE)  # a new command needs its case here
    missing = tmp_path / "nowhere"
    for command, args in sorted(NOWHERE.items()):
        cli, name = command.split()
        main = psvnet_main if cli == "psvnet" else psvdata_main
        argv = [name, *(a.format(x=missing, tmp=tmp_path, o=tmp_path / "o") for a in args)]
        result = CliRunner().invoke(main, argv)
        assert_clean(result, str(missing))
        assert not (tmp_path / "o").exists(), command
