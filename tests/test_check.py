"""``psvdata check``: counts, missing partners, orphans, unreadable files, size mismatches, exit codes."""

from __future__ import annotations

import cv2
import numpy as np
from click.testing import CliRunner
from tinytrees import write_tiny_cityscapes, write_tiny_indoor, write_tiny_kitti, write_tiny_orfd

from psvdata.check import check_raw
from psvdata.cli import main
from psvdata.convert import make_config


def test_clean_trees_pass(tmp_path):
    report = check_raw("kitti", write_tiny_kitti(tmp_path / "k", n_per_cat=2), progress=False)
    assert report.ok and report.counts == {"training": {"um": 2, "umm": 2}}
    assert "OK: 4 frames, no problems" in report.format()
    for name, writer in (("cityscapes", write_tiny_cityscapes), ("orfd", write_tiny_orfd),
                         ("indoor", write_tiny_indoor)):
        report = check_raw(name, writer(tmp_path / name), progress=False)
        assert report.ok, report.format()
    assert check_raw("orfd", tmp_path / "orfd", progress=False).counts["validation"] == {"y0616_1002": 2}


def test_problems_found(tmp_path):
    root = write_tiny_kitti(tmp_path / "k", n_per_cat=2)
    t = root / "training"
    (t / "calib/um_000000.txt").unlink()
    (t / "velodyne/um_000000.bin").unlink()
    path = t / "image_2/um_000001.png"
    path.write_bytes(path.read_bytes()[:100])
    cv2.imwrite(str(t / "gt_image_2/umm_road_000000.png"), np.zeros((10, 10, 3), np.uint8))
    (t / "image_2/umm_000001.png").unlink()
    report = check_raw("kitti", root, progress=False)
    assert not report.ok
    kinds = sorted((p.kind, p.path.split("/")[-1]) for p in report.problems)
    assert kinds == [("bad file", "um_000001.png"), ("missing", "um_000000.bin"), ("missing", "um_000000.txt"),
                     ("orphan", "umm_000001.bin"), ("orphan", "umm_000001.txt"), ("orphan", "umm_road_000001.png"),
                     ("size mismatch", "umm_road_000000.png")]
    text = report.format()
    assert "FAILED: 7 problems in 3 frames" in text and "no calib" in text
    # with depth_u16 as source the scan is not needed but the depth map is
    report = check_raw("kitti", root, make_config("kitti", {"depth_source": "depth_u16"}), progress=False)
    assert ("missing", "um_000000.png") in [(p.kind, p.path.split("/")[-1]) for p in report.problems]


def test_real_kitti_training_reports_missing(real_data):
    report = check_raw("kitti", real_data / "kitti_road", progress=False)
    missing = sorted(p.path.split("/")[-1] for p in report.problems if p.kind == "missing")
    assert missing == ["um_000000.bin", "um_000001.bin", "um_000001.txt"]


def test_cli_exit_codes(tmp_path, real_data):
    runner = CliRunner()
    root = write_tiny_indoor(tmp_path / "i")
    (tmp_path / "none.yaml").write_text("")  # an empty parameters file: the built-in defaults
    res = runner.invoke(main, ["check", "indoor", str(root), "--quiet", "--params", str(tmp_path / "none.yaml")])
    assert res.exit_code == 0 and "OK: 4 frames" in res.output
    res = runner.invoke(main, ["check", "kitti", str(real_data / "kitti_road"), "--quiet",
                               "--params", str(tmp_path / "none.yaml")])
    assert res.exit_code == 1 and "FAILED" in res.output and "um_000001.txt" in res.output
    res = runner.invoke(main, ["check", "kitti", str(real_data / "kitti_road"), "--quiet", "--depth-source",
                               "depth_u16", "--include-testing", "--params", str(tmp_path / "none.yaml")])
    assert res.exit_code == 1 and "testing/um: 1 frames" in res.output
    res = runner.invoke(main, ["check", "orfd", str(tmp_path / "nowhere"), "--quiet"])
    assert res.exit_code == 1 and "[layout]" in res.output and "no such directory" in res.output
