"""Fault injection on raw trees (issue 16): every fault is one clear line naming the file (exit code 2 from
``psvdata convert``, exit 1 with the problem from ``psvdata check``), never a traceback, a stale or a
half-written output; ``--on-error skip`` carries on and records the frame; after the fault is repaired
the rerun converts every frame. Plus: outputs that cannot be written, content-hash up-to-date checks,
parameter changes interrupted half-way, SIGTERM / kill -9 of ``--jobs 2``."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import pandas as pd
import pytest
from click.testing import CliRunner
from tinytrees import write_tiny_cityscapes, write_tiny_indoor, write_tiny_kitti, write_tiny_orfd

from psvdata.cli import main
from psvdata.convert import RECORDS_DIR, ConvertInterrupted, convert, make_config, make_reader, plan
from psvdata.layout import INDEX_FILE, MANIFEST_FILE, MODALITIES, PARTIAL_INDEX_FILE, load_index, load_manifest

PROJECT = Path(__file__).resolve().parents[1]


def _lines(path: Path, key: str, values: str) -> None:
    """Replace the values of calib line ``key:``."""
    path.write_text("\n".join(f"{key}: {values}" if line.startswith(f"{key}:") else line
                              for line in path.read_text().splitlines()) + "\n")


def _json(path: Path, section: str | None, key: str, value: object) -> None:
    data = json.loads(path.read_text())
    (data[section] if section else data)[key] = value
    path.write_text(json.dumps(data))  # NaN / Infinity are written as the JSON extensions Python reads back


def _paint(path: Path, value: tuple[int, ...] | int) -> None:
    """Paint a 3x3 block of a GT PNG with ``value`` (RGB triple or grey level)."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    image[:3, :3] = value[::-1] if isinstance(value, tuple) else value
    cv2.imwrite(str(path), image)


def _half_size(path: Path) -> None:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2)))


def _loop(path: Path) -> None:
    path.unlink()
    path.symlink_to(path.name)  # a link to itself


def _folder(path: Path) -> None:
    path.unlink()
    path.mkdir()


KITTI = "training/calib/umm_000000.txt"
KITTI_IMAGE = "training/image_2/umm_000000.png"
KITTI_GT = "training/gt_image_2/umm_road_000000.png"
CITY_CAMERA = "camera/train/bochum/bochum_000000_000019_camera.json"
CITY_GT = "gtFine/train/bochum/bochum_000000_000019_gtFine_labelIds.png"
ORFD_SEQ = "training/x0613_1001"
ORFD_CALIB = f"{ORFD_SEQ}/calib/1623721491995.txt"
ORFD_GT = f"{ORFD_SEQ}/gt_image/1623721491995_fillcolor.png"

# fault -> (dataset, file broken (relative to the raw root), how, expected message, frame that fails)
FAULTS: dict[str, tuple[str, str, Callable[[Path], None], str, str]] = {
    "kitti P2 NaN": ("kitti", KITTI, lambda p: _lines(p, "P2", " ".join(["nan"] * 12)), "finite numbers for P2",
                     "umm_000000"),
    "kitti P2 infinite": ("kitti", KITTI, lambda p: _lines(p, "P2", "inf 0 100 0 0 inf 30 0 0 0 1 0"),
                          "finite numbers for P2", "umm_000000"),
    "kitti P2 focal 0": ("kitti", KITTI, lambda p: _lines(p, "P2", "0 0 100 0 0 0 30 0 0 0 1 0"),
                         "positive focal lengths in P2", "umm_000000"),
    "kitti Tr_cam_to_road NaN": ("kitti", KITTI, lambda p: _lines(p, "Tr_cam_to_road", " ".join(["nan"] * 12)),
                                 "finite numbers for Tr_cam_to_road", "umm_000000"),
    "kitti R0_rect not a rotation": ("kitti", KITTI, lambda p: _lines(p, "R0_rect", "2 0 0 0 2 0 0 0 2"),
                                     "a rotation in R0_rect", "umm_000000"),
    "kitti half-size image": ("kitti", KITTI_IMAGE, _half_size, "principal point near the centre of the 32x100",
                              "umm_000000"),
    "kitti GT white": ("kitti", KITTI_GT, lambda p: _paint(p, (255, 255, 255)),
                                 r"only the KITTI road GT colours.*found \(255, 255, 255\) x 9", "umm_000000"),
    "kitti image symlink loop": ("kitti", KITTI_IMAGE, _loop, "a symlink loop", "umm_000000"),
    "kitti calib is a directory": ("kitti", KITTI, _folder, "found a directory", "umm_000000"),
    "cityscapes fy < 0": ("cityscapes", CITY_CAMERA, lambda p: _json(p, "intrinsic", "fy", -100.0),
                          "positive focal lengths", "bochum_000000_000019"),
    "cityscapes baseline NaN": ("cityscapes", CITY_CAMERA, lambda p: _json(p, "extrinsic", "baseline", float("nan")),
                                "a finite number extrinsic.baseline", "bochum_000000_000019"),
    "cityscapes label id 200": ("cityscapes", CITY_GT, lambda p: _paint(p, 200),
                                r"only the Cityscapes label ids 0-33, found 200 x 9", "bochum_000000_000019"),
    "orfd cam_K zeros": ("orfd", ORFD_CALIB, lambda p: _lines(p, "cam_K", " ".join(["0"] * 9)),
                         "positive focal lengths in cam_K", "x0613_1001_1623721491995"),
    "orfd cam_K NaN": ("orfd", ORFD_CALIB, lambda p: _lines(p, "cam_K", "nan 0 60 0 nan 37 0 0 1"),
                       "finite numbers for cam_K", "x0613_1001_1623721491995"),
    "orfd GT grey 100": ("orfd", ORFD_GT, lambda p: _paint(p, 100), r"only the ORFD GT values.*found 100 x 9",
                         "x0613_1001_1623721491995"),
    "orfd GT missing": ("orfd", ORFD_GT, lambda p: p.unlink(), "--no-gt", "x0613_1001_1623721491995"),
    "indoor fx NaN": ("indoor", "lab/camera.json", lambda p: _json(p, None, "fx", float("nan")),
                      "a positive finite number 'fx'", "lab_000000"),
    "indoor fx Infinity": ("indoor", "lab/camera.json", lambda p: _json(p, None, "fx", float("inf")),
                           "a positive finite number 'fx'", "lab_000000"),
}
NAMED = {"kitti half-size image": KITTI}  # the calibration the image no longer fits
WRITERS = {
    "kitti": lambda root: write_tiny_kitti(root, n_per_cat=1, n_testing=0),
    "cityscapes": lambda root: write_tiny_cityscapes(root, splits=("train",)),
    "orfd": lambda root: write_tiny_orfd(root, {"training": ("x0613_1001",)}, n_per_seq=2),
    "indoor": lambda root: write_tiny_indoor(root, n_per_seq=1),
}
FAST = {"kitti": ["--densify", "nearest"]}


def invoke(args: list[str]):
    return CliRunner().invoke(main, args)


def assert_clean(result, code: int, *named: str) -> None:
    """Exit ``code``, no traceback, every string of ``named`` in the output."""
    assert result.exit_code == code, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    for text in named:
        assert text in result.output, (text, result.output)


def _params(tmp_path: Path) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text("")  # built-in defaults
    return path


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_raw_fault_is_named_skipped_and_repaired(tmp_path: Path, fault: str) -> None:
    dataset, rel, breaks, message, frame = FAULTS[fault]
    root = WRITERS[dataset](tmp_path / "raw")
    n_frames = len(plan(dataset, make_reader(dataset, root, make_config(dataset)), make_config(dataset)))
    backup = tmp_path / "backup"
    shutil.copy2(root / rel, backup)
    breaks(root / rel)
    out = tmp_path / "p"
    args = ["convert", dataset, "--root", str(root), "--out", str(out), "--quiet", "--params", str(_params(tmp_path)),
            *FAST.get(dataset, [])]
    failed = invoke(args)
    assert_clean(failed, 2, str(root / NAMED.get(fault, rel)))
    assert re.search(message, failed.output), failed.output
    assert not (out / INDEX_FILE).exists() and load_manifest(out)["status"] == "failed"  # nothing reads it as done
    assert not list(out.rglob(f"{frame}.*")) and not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    checked = invoke(["check", dataset, str(root), "--quiet", "--params", str(_params(tmp_path))])
    assert_clean(checked, 1, "FAILED", str(root / NAMED.get(fault, rel)))  # check and convert agree
    skipped = invoke([*args, "--on-error", "skip"])
    assert_clean(skipped, 0, f"skipped train/{frame}", "1 skipped")
    assert frame not in set(load_index(out).frame) and len(load_index(out)) == n_frames - 1
    if (root / rel).is_dir() and not (root / rel).is_symlink():
        (root / rel).rmdir()
    else:
        (root / rel).unlink(missing_ok=True)
    shutil.copy2(backup, root / rel)
    repaired = invoke(args)
    assert_clean(repaired, 0, "1 frames written")
    assert len(load_index(out)) == n_frames and load_manifest(out)["status"] == "complete"


def test_unknown_labels_ignore_and_no_gt_options(tmp_path: Path) -> None:
    root = write_tiny_orfd(tmp_path / "raw", {"training": ("x0613_1001",)}, n_per_seq=2)
    _paint(root / ORFD_GT, 100)
    out = tmp_path / "p"
    base = ["convert", "orfd", "--root", str(root), "--out", str(out), "--quiet", "--params", str(_params(tmp_path))]
    assert_clean(invoke([*base, "--unknown-labels", "ignore"]), 0, "2 frames written")
    label = cv2.imread(str(out / load_index(out).label[1]), cv2.IMREAD_UNCHANGED)
    assert (label[:3, :3] == 255).all()  # the unknown value is not evaluated
    (root / ORFD_GT).unlink()
    assert_clean(invoke([*base, "--no-gt", "--unknown-labels", "ignore"]), 0)
    assert list(load_index(out).has_label) == [True, False]


@pytest.mark.parametrize("where", ["a file", "under a file", "read-only folder"])
def test_output_that_cannot_be_written(tmp_path: Path, where: str) -> None:
    root = write_tiny_indoor(tmp_path / "raw", sequences=("lab",), n_per_seq=1)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = {"a file": blocker, "under a file": blocker / "p", "read-only folder": tmp_path / "ro"}[where]
    if where == "read-only folder":
        if os.geteuid() == 0:
            pytest.skip("root writes into read-only folders")
        out.mkdir()
        out.chmod(0o555)
    result = invoke(["convert", "indoor", "--root", str(root), "--out", str(out), "--params", str(_params(tmp_path))])
    assert_clean(result, 2, str(out if where != "under a file" else out))
    assert blocker.read_text() == "x"


def test_permission_denied_raw_file(tmp_path: Path) -> None:
    if os.geteuid() == 0:
        pytest.skip("root reads files without read permission")
    root = write_tiny_indoor(tmp_path / "raw", sequences=("lab",), n_per_seq=1)
    (root / "lab/depth/000000.png").chmod(0)
    result = invoke(["convert", "indoor", "--root", str(root), "--out", str(tmp_path / "p"),
                     "--params", str(_params(tmp_path))])
    assert_clean(result, 2, "000000.png", "Permission denied")


@pytest.mark.parametrize("where", ["raw file", "output folder"])
def test_permission_denied_simulated(tmp_path: Path, monkeypatch, where: str) -> None:
    """The same faults as above for root, who may read and write anything: the OS error is simulated."""
    import psvdata.convert.runner
    import psvdata.io

    root = write_tiny_indoor(tmp_path / "raw", sequences=("lab",), n_per_seq=1)
    denied = root / "lab/depth/000000.png" if where == "raw file" else tmp_path / "p"

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied", str(denied))

    if where == "raw file":
        real_read, real_open = Path.read_bytes, open
        monkeypatch.setattr(Path, "read_bytes", lambda p: refuse() if p == denied else real_read(p))
        monkeypatch.setattr(psvdata.convert.runner, "open", lambda p, *a, **k: refuse() if Path(p) == denied
                            else real_open(p, *a, **k), raising=False)
    else:
        monkeypatch.setattr(psvdata.io.tempfile, "mkstemp", refuse)
    result = invoke(["convert", "indoor", "--root", str(root), "--out", str(tmp_path / "p"),
                     "--params", str(_params(tmp_path))])
    assert_clean(result, 2, "Permission denied", str(denied))
    assert not list((tmp_path / "p").rglob("*.png"))
    if where == "raw file":  # check reads without hashing: the reader names the file too
        checked = invoke(["check", "indoor", str(root), "--quiet", "--params", str(_params(tmp_path))])
        assert_clean(checked, 1, "Permission denied", str(denied))


def test_restored_old_mtime_is_not_up_to_date(tmp_path: Path) -> None:
    root = write_tiny_kitti(tmp_path / "raw", n_per_cat=1, n_testing=0, categories=("um",))
    cfg = make_config("kitti", {"densify": "nearest"})
    out = tmp_path / "p"
    convert("kitti", root, out, cfg, progress=False)
    gt = root / "training/gt_image_2/um_road_000000.png"
    stat = gt.stat()
    image = cv2.imread(str(gt))
    image[-5:] = (0, 0, 255)  # BGR red: the bottom rows become non-road
    cv2.imwrite(str(gt), image)
    os.utime(gt, ns=(stat.st_atime_ns, stat.st_mtime_ns))  # as cp -p or unzip restore it
    again = convert("kitti", root, out, cfg, progress=False)
    assert (again.written, again.up_to_date) == (1, 0)
    label = cv2.imread(str(out / load_index(out).label[0]), cv2.IMREAD_UNCHANGED)
    assert (label[-5:] == 0).all()  # the new label, not the stale one


def test_changed_parameters_failing_half_way_never_mix(tmp_path: Path) -> None:
    root = write_tiny_kitti(tmp_path / "raw", n_per_cat=2, n_testing=0)
    out = tmp_path / "p"
    convert("kitti", root, out, make_config("kitti", {"densify": "nearest"}), progress=False)
    old = load_manifest(out)["fingerprint"]
    (root / "training/velodyne/umm_000000.bin").write_bytes(b"\0" * 6)
    with pytest.raises(Exception, match="multiple of 16 bytes"):
        convert("kitti", root, out, make_config("kitti", {"densify": "none"}), progress=False)
    manifest = load_manifest(out)
    assert manifest["status"] == "failed" and manifest["fingerprint"] != old and not (out / INDEX_FILE).exists()
    partial = pd.read_csv(out / PARTIAL_INDEX_FILE, dtype=str)
    for frame, split in zip(partial.frame, partial.split, strict=True):  # only frames of the new parameters
        record = json.loads((out / RECORDS_DIR / split / f"{frame}.json").read_text())
        assert record["fingerprint"] == manifest["fingerprint"]
    rerun = convert("kitti", root, out, make_config("kitti", {"densify": "nearest", "on_error": "skip"}),
                    progress=False)
    assert rerun.up_to_date == 4 - 1 - len(partial)  # frames redone under "none" are not called up to date
    manifest = load_manifest(out)
    for row in load_index(out).itertuples():
        record = json.loads((out / RECORDS_DIR / row.split / f"{row.frame}.json").read_text())
        assert record["fingerprint"] == manifest["fingerprint"]


def test_jobs_1_interrupted_keeps_the_finished_frames(tmp_path: Path, monkeypatch) -> None:
    import psvdata.convert.frame

    root = write_tiny_indoor(tmp_path / "raw", sequences=("lab",), n_per_seq=3)
    real = psvdata.convert.frame.write_npy
    calls = []

    def signal_mid_frame(*args, **kwargs):  # the second frame's RGB and depth are written, its normals not
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(*args, **kwargs)

    monkeypatch.setattr(psvdata.convert.frame, "write_npy", signal_mid_frame)
    with pytest.raises(ConvertInterrupted, match="SIGTERM"):
        convert("indoor", root, tmp_path / "p", progress=False)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # the handler is restored
    assert list(pd.read_csv(tmp_path / "p" / PARTIAL_INDEX_FILE, dtype=str).frame) == ["lab_000000"]
    assert load_manifest(tmp_path / "p")["status"] == "interrupted"
    assert sorted(p.name for p in (tmp_path / "p").rglob("*.*") if p.is_file()) == [
        "index.partial.csv", "lab_000000.json", "lab_000000.json", "lab_000000.npy", "lab_000000.png",
        "lab_000000.png", "manifest.json"]  # calib + record, normals, rgb + depth: nothing of frame 2
    monkeypatch.setattr(psvdata.convert.frame, "write_npy", real)
    again = convert("indoor", root, tmp_path / "p", progress=False)
    assert (again.written, again.up_to_date) == (2, 1)


def _session(pid: int) -> list[str]:
    ps = subprocess.run(["ps", "-o", "pid=,args=", "-s", str(pid)], capture_output=True, text=True).stdout
    return [line for line in ps.splitlines() if line.strip()]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_jobs_2_stopped_by_a_signal_leaves_no_process(tmp_path: Path, sig: signal.Signals) -> None:
    root = write_tiny_kitti(tmp_path / "raw", n_per_cat=8, n_testing=0)
    out = tmp_path / "p"
    args = [str(Path(sys.executable).parent / "psvdata"), "convert", "kitti", "--root", str(root), "--out", str(out),
            "--jobs", "2", "--densify", "nearest", "--quiet", "--params", str(_params(tmp_path))]
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.Popen(args, cwd=PROJECT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    while not list(out.glob(f"{RECORDS_DIR}/*/*.json")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    workers = len(_session(proc.pid))
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    for _ in range(50):  # orphans notice the parent's death within moments
        if not _session(proc.pid):
            break
        time.sleep(0.1)
    assert workers >= 4  # parent, forkserver, resource tracker and the workers were running
    assert _session(proc.pid) == []
    assert b"Traceback" not in err
    if sig == signal.SIGTERM:
        assert proc.returncode == 128 + signal.SIGTERM and b"interrupted by SIGTERM" in err
        assert load_manifest(out)["status"] == "interrupted" and not (out / INDEX_FILE).exists()
        kept = pd.read_csv(out / PARTIAL_INDEX_FILE, dtype=str)
        assert 0 < len(kept) < 16
        assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]  # nothing half-written
        written = {p.relative_to(out).as_posix() for p in out.glob("*/*/*") if not p.is_relative_to(out / RECORDS_DIR)}
        assert written == {row[m] for row in kept.to_dict("records") for m in MODALITIES if isinstance(row[m], str)}
    rerun = convert("kitti", root, out, make_config("kitti", {"densify": "nearest"}), progress=False)
    assert rerun.written + rerun.up_to_date == 16 and rerun.up_to_date > 0
    assert json.loads((out / MANIFEST_FILE).read_text())["status"] == "complete"
