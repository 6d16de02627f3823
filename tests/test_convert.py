"""``psvdata convert``: outputs in the prepared layout, splits, reruns, parallelism, bad input, CLI."""

from __future__ import annotations

import hashlib
import json
import os
import shutil

import cv2
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from tinytrees import write_tiny_cityscapes, write_tiny_indoor, write_tiny_kitti, write_tiny_orfd

from psvdata.cli import main
from psvdata.convert import convert, make_config
from psvdata.errors import ConfigError, DataError
from psvdata.layout import INDEX_COLUMNS, PARTIAL_INDEX_FILE, load_index, load_manifest, prepared_frames
from psvdata.readers.kitti import KittiRoad


def _files(out):
    """Relative path -> sha1 of every file of a prepared folder except the manifest."""
    return {str(p.relative_to(out)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(out.rglob("*")) if p.is_file() and p.name != "manifest.json"}


@pytest.fixture(scope="module")
def kitti_tree(tmp_path_factory):
    return write_tiny_kitti(tmp_path_factory.mktemp("raw") / "kitti", n_per_cat=2, depth_u16=True)


def test_kitti_outputs_match_layout_and_raw(kitti_tree, tmp_path):
    out = tmp_path / "p"
    result = convert("kitti", kitti_tree, out, make_config("kitti", {"include_testing": True}), progress=False)
    assert (result.written, result.up_to_date, result.skipped) == (6, 0, [])
    index = load_index(out)
    assert list(index.columns) == list(INDEX_COLUMNS)
    assert result.counts == {"benchmark": 2, "test": 2, "train": 2}
    test = index[index.split == "test"]
    assert sorted(test.category) == ["um", "umm"]  # stratified: one test frame per category
    manifest = load_manifest(out)
    assert manifest["counts"] == result.counts and manifest["labelled"] == {"test": 2, "train": 2}
    assert manifest["parameters"]["categories"] == ["um", "umm"] and manifest["status"] == "complete"
    raw = {f.frame: f for f in KittiRoad(kitti_tree).frames("training")}
    for frame in prepared_frames(out):
        assert frame.normals().shape == (3, 64, 200)
        if frame.row["split"] == "benchmark":
            assert not frame.has_label and frame.row["label"] == ""
            continue
        src = raw[frame.frame]
        np.testing.assert_array_equal(frame.rgb(), src.image())
        np.testing.assert_array_equal(frame.label(), src.label())
        calib = frame.calib()
        assert calib["camera_height_m"] == pytest.approx(1.597134401910)
        np.testing.assert_allclose(calib["K"], src.calib().K)
        depth = frame.depth()
        assert 0.02 < (depth > 0).mean() < 0.8 and depth.max() <= 31  # densified scan of road + wall at 30 m
        n = frame.normals()
        road = (depth > 0) & (np.arange(64)[:, None] > 45)
        assert np.median(n[1][road]) < -0.95  # the road faces up
        assert frame.row["src_depth"] == f"training/velodyne/{frame.frame}.bin"


def test_kitti_split_deterministic_and_seeded(kitti_tree, tmp_path):
    def test_frames(seed, fraction=0.5):
        cfg = make_config("kitti", {"split_seed": seed, "test_fraction": fraction})
        from psvdata.convert import make_reader, plan
        return [j.frame.frame for j in plan("kitti", make_reader("kitti", kitti_tree, cfg), cfg) if j.split == "test"]

    assert test_frames(0) == test_frames(0)
    assert len(test_frames(0)) == 2 and {f.split("_")[0] for f in test_frames(0)} == {"um", "umm"}
    assert len({tuple(test_frames(s)) for s in range(8)}) > 1
    assert test_frames(0, 0.0) == [] and len(test_frames(0, 1.0)) == 4
    with pytest.raises(ConfigError, match="test_fraction"):
        make_config("kitti", {"test_fraction": 1.5})
    with pytest.raises(ConfigError, match="unknown keys \\['colour'\\]"):
        make_config("kitti", {"colour": 1})


FAST = {"densify": "nearest"}  # linear densification is exercised in the first test only (slow on 2 busy cores)


def test_rerun_skips_up_to_date_and_redoes_changed(kitti_tree, tmp_path):
    out = tmp_path / "p"
    convert("kitti", kitti_tree, out, make_config("kitti", FAST), progress=False)
    rgb = out / load_index(out).rgb[0]
    stem = rgb.stem
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*.png")}
    again = convert("kitti", kitti_tree, out, make_config("kitti", FAST | {"jobs": 1, "on_error": "skip"}),
                    progress=False)
    assert (again.written, again.up_to_date) == (0, 4)  # run options do not invalidate outputs
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*.png")} == before
    calib = kitti_tree / f"training/calib/{stem}.txt"
    future = rgb.stat().st_mtime + 100
    os.utime(calib, (future, future))
    try:
        touched = convert("kitti", kitti_tree, out, make_config("kitti", FAST), progress=False)
    finally:
        os.utime(calib, None)
    assert (touched.written, touched.up_to_date) == (0, 4)  # a newer mtime, the same content: up to date
    text, stat = calib.read_text(), calib.stat()
    calib.write_text(text.replace("P0: 1.", "P0: 2.", 1))  # changed content, old mtime restored (cp -p, unzip)
    os.utime(calib, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    try:
        changed = convert("kitti", kitti_tree, out, make_config("kitti", FAST), progress=False)
    finally:
        calib.write_text(text)
    assert (changed.written, changed.up_to_date) == (1, 3)
    other = convert("kitti", kitti_tree, out, make_config("kitti", {"densify": "none", "test_fraction": 1.0}),
                    progress=False)
    assert (other.written, other.up_to_date) == (4, 0)
    assert load_manifest(out)["parameters"]["densify"] == "none"
    assert not list((out / "train").rglob("*.*"))  # frames that moved to test leave nothing behind in train
    (out / "test/rgb/.um_000000.png.x.png.tmp").write_bytes(b"")  # leftover of an interrupted run
    convert("kitti", kitti_tree, out, make_config("kitti", {"densify": "none", "test_fraction": 1.0}), progress=False)
    assert _no_temp_files(out) == []


def test_jobs_2_identical_to_jobs_1(kitti_tree, tmp_path):
    a = convert("kitti", kitti_tree, tmp_path / "a", make_config("kitti", FAST), progress=False)
    b = convert("kitti", kitti_tree, tmp_path / "b", make_config("kitti", FAST | {"jobs": 2}), progress=False)
    assert a.written == b.written == 4
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    ma, mb = load_manifest(tmp_path / "a"), load_manifest(tmp_path / "b")
    assert ma["run"]["jobs"] == 1 and mb["run"]["jobs"] == 2
    assert {k: v for k, v in ma.items() if k != "run"} == {k: v for k, v in mb.items() if k != "run"}


def _no_temp_files(out):
    return [p for p in out.rglob("*") if p.name.startswith(".") or p.name.endswith(".tmp")]


def _corrupt(tree, what):
    """Break one file of training frame umm_000000 of a tiny KITTI tree; returns the file broken."""
    t = tree / "training"
    if what == "truncated png":
        path = t / "image_2/umm_000000.png"
        path.write_bytes(path.read_bytes()[:200])
    elif what == "bin not multiple of 16":
        path = t / "velodyne/umm_000000.bin"
        path.write_bytes(path.read_bytes()[:-6])
    elif what == "calib missing key":
        path = t / "calib/umm_000000.txt"
        path.write_text("\n".join(x for x in path.read_text().splitlines() if not x.startswith("P2")))
    elif what == "gt size mismatch":
        path = t / "gt_image_2/umm_road_000000.png"
        cv2.imwrite(str(path), np.zeros((32, 100, 3), np.uint8))
    elif what == "empty scan":
        path = t / "velodyne/umm_000000.bin"
        path.write_bytes(b"")
    elif what == "scan behind camera":
        path = t / "velodyne/umm_000000.bin"
        np.array([[-5, 0, 0, 1], [-10, 1, -1, 1]], "<f4").tofile(path)
    elif what == "nan scan":
        path = t / "velodyne/umm_000000.bin"
        np.array([[5, 0, np.nan, 1]], "<f4").tofile(path)
    return path


BAD = {
    "truncated png": "do not decode as a complete PNG",
    "bin not multiple of 16": "multiple of 16 bytes",
    "calib missing key": "missing key P2",
    "gt size mismatch": "road GT of the image's size 64x200.*32x100",
    "empty scan": "at least one point",
    "scan behind camera": "none projecting into the image",
    "nan scan": "NaN",
}


@pytest.mark.parametrize("what", sorted(BAD))
def test_bad_kitti_input_fail_and_skip(tmp_path, what):
    tree = write_tiny_kitti(tmp_path / "k", n_per_cat=1)
    broken = _corrupt(tree, what)
    out = tmp_path / "p"
    with pytest.raises(DataError, match=BAD[what]) as info:
        convert("kitti", tree, out, make_config("kitti", FAST), progress=False)
    assert str(broken) in str(info.value)  # the error names the file
    assert _no_temp_files(out) == []
    with pytest.raises(DataError, match="last conversion did not finish"):
        load_index(out)  # a failed run cannot be loaded as a dataset
    partial = pd.read_csv(out / PARTIAL_INDEX_FILE, dtype=str)
    assert list(partial.frame) == ["um_000000"]  # finished frames only, kept for the rerun
    assert not list(out.rglob("umm_000000*"))  # nothing of the bad frame
    assert load_manifest(out)["status"] == "failed"
    result = convert("kitti", tree, out, make_config("kitti", FAST | {"on_error": "skip"}), progress=False)
    assert [s["frame"] for s in result.skipped] == ["umm_000000"] and str(broken) in result.skipped[0]["error"]
    manifest = load_manifest(out)
    assert manifest["skipped"] == result.skipped and manifest["status"] == "complete"
    assert list(load_index(out).frame) == ["um_000000"] and result.up_to_date == 1


def test_fail_in_parallel_leaves_no_partial_frames(tmp_path):
    tree = write_tiny_kitti(tmp_path / "k", n_per_cat=2)
    _corrupt(tree, "truncated png")
    out = tmp_path / "p"
    with pytest.raises(DataError, match="umm_000000.png"):
        convert("kitti", tree, out, make_config("kitti", FAST | {"jobs": 2}), progress=False)
    assert _no_temp_files(out) == []
    indexed = set(pd.read_csv(out / PARTIAL_INDEX_FILE, dtype=str).frame)
    assert "umm_000000" not in indexed
    for p in out.glob("*/*/*"):
        assert p.stem in indexed  # every written file belongs to an indexed frame


def test_depth_u16_zero_depth_and_size_errors(kitti_tree, tmp_path):
    tree = write_tiny_kitti(tmp_path / "k", n_per_cat=1, categories=("um",), depth_u16=True)
    cfg = make_config("kitti", {"depth_source": "depth_u16"})
    out = tmp_path / "p"
    assert convert("kitti", tree, out, cfg, progress=False).written == 1
    depth = prepared_frames(out)[0].depth()
    assert depth.max() == pytest.approx(30.0, abs=1 / 256)
    path = tree / "training/depth_u16/um_000000.png"
    cv2.imwrite(str(path), np.zeros((64, 200), np.uint16))
    with pytest.raises(DataError, match="um_000000.png: expected some pixels with depth > 0, found an all-zero"):
        convert("kitti", tree, out, cfg, progress=False)
    cv2.imwrite(str(path), np.ones((60, 200), np.uint16))
    with pytest.raises(DataError, match="depth_u16 map of the image's size"):
        convert("kitti", tree, out, cfg, progress=False)


def test_cityscapes_bad_disparity_and_label(tmp_path):
    tree = write_tiny_cityscapes(tmp_path / "c", cities=("aachen",), splits=("train",))
    disp = next((tree / "disparity/train/aachen").iterdir())
    cv2.imwrite(str(disp), np.ones((64, 128), np.uint16))  # p = 1 everywhere: d = 0, invalid
    with pytest.raises(DataError, match="_disparity.png: expected some pixels with depth > 0"):
        convert("cityscapes", tree, tmp_path / "p", progress=False)
    cv2.imwrite(str(disp), np.ones((32, 128), np.uint16))
    with pytest.raises(DataError, match="disparity map of the image's size 64x128"):
        convert("cityscapes", tree, tmp_path / "p", progress=False)
    write_tiny_cityscapes(tmp_path / "c", cities=("aachen",), splits=("train",))
    gt = next((tree / "gtFine/train/aachen").iterdir())
    cv2.imwrite(str(gt), np.zeros((64, 100), np.uint8))
    with pytest.raises(DataError, match="labelIds.png: expected a label map of the image's size"):
        convert("cityscapes", tree, tmp_path / "p", progress=False)
    with pytest.raises(ValueError, match="unknown dataset 'kity'"):
        convert("kity", tree, tmp_path / "p", progress=False)


def test_root_errors(tmp_path):
    with pytest.raises(DataError, match="no such directory"):
        convert("kitti", tmp_path / "none", tmp_path / "p", progress=False)
    (tmp_path / "wrong/images").mkdir(parents=True)
    with pytest.raises(DataError, match="KITTI road tree"):
        convert("kitti", tmp_path / "wrong", tmp_path / "p", progress=False)
    write_tiny_kitti(tmp_path / "k", n_per_cat=1, categories=("uu",))
    with pytest.raises(DataError, match="no frames"):
        convert("kitti", tmp_path / "k", tmp_path / "p", progress=False)


def test_cityscapes_orfd_indoor(tmp_path):
    cs = convert("cityscapes", write_tiny_cityscapes(tmp_path / "c"), tmp_path / "pc", progress=False)
    assert cs.counts == {"test": 2, "train": 2}
    frame = prepared_frames(tmp_path / "pc", "test")[0]
    depth = frame.depth()
    assert depth[:2].max() == 0 and depth[40:].max() > 0  # invalid disparity rows stay empty
    assert frame.calib()["camera_height_m"] == pytest.approx(1.22)
    np.testing.assert_array_equal(frame.label()[-2, 60:68], 1)
    orfd = convert("orfd", write_tiny_orfd(tmp_path / "o"), tmp_path / "po", progress=False)
    assert orfd.counts == {"test": 2, "train": 2, "val": 2}
    n = prepared_frames(tmp_path / "po", "val")[0].normals()
    assert np.median(n[1, 60:]) < -0.95 and np.isfinite(n).all()
    indoor = convert("indoor", write_tiny_indoor(tmp_path / "i"), tmp_path / "pi", progress=False)
    assert indoor.counts == {"train": 4}
    index = load_index(tmp_path / "pi")
    assert not index.has_label.any() and set(index.sequence) == {"lab", "office"}
    assert prepared_frames(tmp_path / "pi")[0].calib()["camera_height_m"] == 0.8


def test_orfd_and_indoor_bad_depth(tmp_path):
    tree = write_tiny_orfd(tmp_path / "o", sequences={"training": ("a",)}, n_per_seq=1)
    depth = next((tree / "training/a/dense_depth").iterdir())
    cv2.imwrite(str(depth), np.zeros((72, 128), np.uint16))
    with pytest.raises(DataError, match="all pixels 0"):
        convert("orfd", tree, tmp_path / "p", progress=False)
    next((tree / "training/a/gt_image").iterdir()).unlink()
    cv2.imwrite(str(depth), np.ones((72, 128), np.uint16))
    with pytest.raises(DataError, match="no such file"):
        convert("orfd", tree, tmp_path / "p", progress=False)
    result = convert("orfd", tree, tmp_path / "p", make_config("orfd", {"require_gt": False}), progress=False)
    assert result.counts == {"train": 1} and not load_index(tmp_path / "p").has_label.any()
    indoor = write_tiny_indoor(tmp_path / "i", sequences=("s",), n_per_seq=1)
    cv2.imwrite(str(indoor / "s/depth/000000.png"), np.zeros((48, 64), np.uint16))
    with pytest.raises(DataError, match="000000.png: expected a depth map with some valid"):
        convert("indoor", indoor, tmp_path / "pi", progress=False)


def test_real_orfd_and_kitti_depth_u16(real_data, tmp_path):
    seq = "testing/y0613_1242"
    for sub, suffix in (("image_data", ".png"), ("dense_depth", ".png"), ("calib", ".txt")):  # one real frame
        (tmp_path / "orfd" / seq / sub).mkdir(parents=True)
        shutil.copy(real_data / "orfd" / seq / sub / f"1623721491895{suffix}", tmp_path / "orfd" / seq / sub)
    result = convert("orfd", tmp_path / "orfd", tmp_path / "o", make_config("orfd", {"require_gt": False}),
                     progress=False)
    assert result.counts == {"test": 1}
    frame = prepared_frames(tmp_path / "o")[0]
    n = frame.normals()
    assert n.shape == (3, 720, 1280) and np.isfinite(n).all()
    np.testing.assert_allclose(frame.calib()["K"][0][0], 1487.752825)
    cfg = make_config("kitti", {"depth_source": "depth_u16", "include_testing": True, "on_error": "skip"})
    kitti = convert("kitti", real_data / "kitti_road", tmp_path / "k", cfg, progress=False)
    assert kitti.counts == {"benchmark": 1}
    assert sorted(s["frame"] for s in kitti.skipped) == ["um_000000", "um_000001"]  # no depth_u16 / calib
    n = prepared_frames(tmp_path / "k")[0].normals()
    assert np.median(n[1, 330:, 500:700]) < -0.9  # road faces up in the lower middle


def test_cli_convert_params_and_flags(kitti_tree, tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("convert:\n  kitti:\n    test_fraction: 0.0\n    densify: nearest\n")
    runner = CliRunner()
    res = runner.invoke(main, ["convert", "kitti", "--root", str(kitti_tree), "--out", str(tmp_path / "p"),
                               "--params", str(params), "--split-seed", "3", "--categories", "um", "--quiet"])
    assert res.exit_code == 0, res.output
    assert "convert kitti: 2 frames written, 0 up to date, 0 skipped" in res.output
    parameters = json.loads((tmp_path / "p/manifest.json").read_text())["parameters"]
    assert parameters["densify"] == "nearest" and parameters["split_seed"] == 3 and parameters["categories"] == ["um"]
    res = runner.invoke(main, ["convert", "kity", "--root", "x", "--out", "y"])
    assert res.exit_code == 2 and "'kity' is not one of" in res.output
    (tmp_path / "none.yaml").write_text("")  # an empty parameters file: the built-in defaults
    res = runner.invoke(main, ["convert", "indoor", "--root", str(kitti_tree), "--out", str(tmp_path / "q"),
                               "--params", str(tmp_path / "none.yaml")])
    assert res.exit_code == 2 and "INDOOR tree" in res.output
    res = runner.invoke(main, ["convert", "orfd", "--root", str(kitti_tree), "--out", str(tmp_path / "q"),
                               "--densify", "none", "--params", str(tmp_path / "none.yaml")])
    assert res.exit_code == 2 and "unknown keys ['densify']" in res.output


def test_real_scan_whole_frame(real_data, tmp_path):
    """A real HDL-64E scan + its calib (object benchmark, + a road Tr_cam_to_road line) in a road tree."""
    t = tmp_path / "kitti/training"
    for sub in ("image_2", "calib", "velodyne", "gt_image_2"):
        (t / sub).mkdir(parents=True)
    obj = real_data / "kitti_object/training"
    shutil.copy(obj / "image_2/000001.png", t / "image_2/um_000000.png")
    shutil.copy(obj / "velodyne/000001.bin", t / "velodyne/um_000000.bin")
    road_line = (real_data / "kitti_road/training/calib/um_000000.txt").read_text().splitlines()[-1]
    (t / "calib/um_000000.txt").write_text((obj / "calib/000001.txt").read_text().strip() + "\n" + road_line + "\n")
    shutil.copy(real_data / "kitti_road/training/gt_image_2/um_road_000000.png", t / "gt_image_2/um_road_000000.png")
    result = convert("kitti", tmp_path / "kitti", tmp_path / "p", make_config("kitti", {"test_fraction": 0.0}),
                     progress=False)
    assert result.counts == {"train": 1}
    frame = prepared_frames(tmp_path / "p")[0]
    depth, normals = frame.depth(), frame.normals()
    assert depth[:110].max() == 0  # nothing above the top LiDAR row
    assert 0.3 < (depth > 0).mean() < 0.8 and depth.max() < 90
    assert np.median(normals[1, 340:370, 500:700]) < -0.9  # the road in front faces up
    assert np.isfinite(normals).all()


def test_rgb_copied_when_rgb8_else_reencoded(tmp_path):
    tree = write_tiny_indoor(tmp_path / "i", sequences=("s",), n_per_seq=2)
    rgba = cv2.cvtColor(cv2.imread(str(tree / "s/rgb/000001.png")), cv2.COLOR_BGR2BGRA)
    cv2.imwrite(str(tree / "s/rgb/000001.png"), rgba)  # 4 channels: must be re-encoded as RGB
    convert("indoor", tree, tmp_path / "p", progress=False)
    assert (tmp_path / "p/train/rgb/s_000000.png").read_bytes() == (tree / "s/rgb/000000.png").read_bytes()
    again = cv2.imread(str(tmp_path / "p/train/rgb/s_000001.png"), cv2.IMREAD_UNCHANGED)
    assert again.shape == (48, 64, 3)
    np.testing.assert_array_equal(again, rgba[..., :3])


# A stand-in frame job: five 8 MiB arrays live at once (a frame's temporaries), three frames' worth; prints the
# largest number of minor page faults of a later frame, run by the conversion's runner or directly.
_FRAME_FAULTS_SCRIPT = '''
import resource, sys
import numpy as np
from psvdata.convert.workers import run_jobs


def frame(job):
    faults = []
    for _ in range(3):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        arrays = [np.ones(1 << 20) for _ in range(5)]
        del arrays
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    return "ok", max(faults[1:])


if __name__ == "__main__":
    if sys.argv[1] == "direct":
        print(frame(0)[1])
    else:
        print(max(result for _, _, result in run_jobs(frame, [0, 1, 2, 3], int(sys.argv[1]), stop=lambda: False)))
'''


def test_conversion_processes_keep_freed_memory(tmp_path):
    """The conversion's processes (the workers with --jobs 2, the process itself with --jobs 1) keep freed
    memory (psvdata.memory.keep_freed_memory): a frame's large arrays are not faulted in again each frame.
    Run directly, without the runner, the same frame faults (so this test can fail)."""
    import subprocess
    import sys

    script = tmp_path / "frames.py"
    script.write_text(_FRAME_FAULTS_SCRIPT)

    def faults(mode: str) -> int:
        out = subprocess.run([sys.executable, str(script), mode], capture_output=True, text=True, check=True)
        return int(out.stdout.strip())

    assert faults("1") < 100
    assert faults("2") < 100
    assert faults("direct") > 500
