"""``psvnet export kitti-benchmark``: the devkit's BEV lookup, submission naming / size / values on the real
testing frame and on a synthetic um/umm/uu tree, and a perfect prediction scoring MaxF 1 in BEV through the
same transform as ``psvnet evaluate``."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from tinypsv import write_tiny_psv
from tinytrees import write_tiny_kitti

from psvdata.geometry.bev import bev_pixel_map, to_bev
from psvdata.io import read_png
from psvdata.labels import IGNORE, decode_kitti_road_gt
from psvdata.readers.kitti import read_kitti_calib
from psvnet.cli import main
from psvnet.evaluate import BevScorer
from psvnet.export.bev import devkit_pixel_map
from psvnet.export.kitti import KittiBenchmarkConfig, bev_confidence, export_kitti_benchmark, submission_name
from psvnet.metrics import kitti_scores, quantise, threshold_counts


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    return write_tiny_psv(tmp_path_factory.mktemp("kitti") / "model.pt", (32, 96))


def _calib(path: Path) -> dict[str, np.ndarray]:
    c = read_kitti_calib(path, require_road=True)
    return {"P2": c.P2, "R0_rect": c.R0_rect, "Tr_cam_to_road": c.Tr_cam_to_road}


def test_submission_names_follow_the_devkit() -> None:
    assert submission_name("um_000000") == "um_road_000000.png"
    assert submission_name("uu_000099") == "uu_road_000099.png"
    with pytest.raises(ValueError, match="<cat>_<idx>"):
        submission_name("road_000000")


def test_devkit_lookup_truncates_one_based_pixels() -> None:
    # camera 1.5 m above a flat road, level, P2 = K [I | 0]: a cell centre (X, Z) projects to
    # u = fx X / Z + cx, v = fy 1.5 / Z + cy; the devkit takes pixel (floor(u) - 1, floor(v) - 1)
    fx, cx, cy, h = 100.0, 50.3, 20.3, 1.5
    P2 = np.array([[fx, 0, cx, 0], [0, fx, cy, 0], [0, 0, 1, 0]])
    tr = np.hstack([np.eye(3), [[0.0], [-h], [0.0]]])
    pm = devkit_pixel_map(P2, np.eye(3), tr, 60, 100)
    assert pm.rows.shape == (800, 400)
    for r, c in ((0, 0), (0, 200), (799, 200), (400, 123), (799, 0)):
        X, Z = -10 + 0.05 * (c + 0.5), 46 - 0.05 * (r + 0.5)
        u, v = fx * X / Z + cx, fx * h / Z + cy
        inside = 1 <= u <= 100 and 1 <= v <= 60
        assert bool(pm.valid[r, c]) == inside, (r, c, u, v)
        if inside:
            assert (pm.cols[r, c], pm.rows[r, c]) == (math.floor(u) - 1, math.floor(v) - 1)
    assert pm.rows[0, 200] < pm.rows[799, 200] and not pm.valid[799, 0]  # row 0 is the far edge


def test_devkit_lookup_against_the_nearest_pixel_map_on_real_calib(real_data: Path) -> None:
    calib = _calib(real_data / "kitti_road" / "training" / "calib" / "um_000000.txt")
    devkit = devkit_pixel_map(calib["P2"], calib["R0_rect"], calib["Tr_cam_to_road"], 375, 1242)
    nearest = bev_pixel_map(calib["P2"], calib["R0_rect"], calib["Tr_cam_to_road"], 375, 1242)
    both = devkit.valid & nearest.valid
    assert both.sum() > 0.95 * devkit.valid.sum() > 0.9 * 800 * 400
    assert set(np.unique(nearest.cols[both] - devkit.cols[both])) == {1, 2}
    assert set(np.unique(nearest.rows[both] - devkit.rows[both])) == {1, 2}


def test_submission_of_the_real_testing_frame(tmp_path: Path, real_data: Path, checkpoint: Path) -> None:
    root = real_data / "kitti_road"
    result = export_kitti_benchmark(checkpoint, root, tmp_path / "sub", KittiBenchmarkConfig(depth_source="depth_u16"))
    assert result.names == ["um_road_000000.png"]
    bev = cv2.imread(str(result.bev_dir / "um_road_000000.png"), cv2.IMREAD_UNCHANGED)
    persp = cv2.imread(str(result.perspective_dir / "um_road_000000.png"), cv2.IMREAD_UNCHANGED)
    assert bev.shape == (800, 400) and bev.dtype == np.uint8  # 400 wide, 800 high, one channel
    assert persp.shape == (375, 1242) and persp.dtype == np.uint8
    assert set(np.unique(persp)) <= {0, 255} and persp.max() == 255  # PSV-Net's hard polyline region
    calib = _calib(root / "testing" / "calib" / "um_000000.txt")
    assert np.array_equal(bev, bev_confidence(persp, calib)) and bev.max() == 255
    with zipfile.ZipFile(result.zip_path) as zf:
        assert zf.namelist() == ["um_road_000000.png"]
        assert np.array_equal(cv2.imdecode(np.frombuffer(zf.read("um_road_000000.png"), np.uint8),
                                           cv2.IMREAD_UNCHANGED), bev)


def test_cli_exports_every_category_of_a_synthetic_tree(tmp_path: Path, checkpoint: Path) -> None:
    raw = write_tiny_kitti(tmp_path / "raw", n_per_cat=1, size=(48, 160), categories=("um", "umm", "uu"))
    out = tmp_path / "sub"
    result = CliRunner().invoke(main, ["export", "kitti-benchmark", "--checkpoint", str(checkpoint), "--root",
                                       str(raw), "--out", str(out)])
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (out / "bev").iterdir())
    assert names == ["um_road_000000.png", "umm_road_000000.png", "uu_road_000000.png"]
    assert all(read_png(out / "bev" / n, mode="gray").shape == (800, 400) for n in names)
    assert sorted(p.name for p in (out / "perspective").iterdir()) == names
    missing = CliRunner().invoke(main, ["export", "kitti-benchmark", "--checkpoint", str(checkpoint), "--root",
                                        str(raw), "--out", str(out), "--categories", "um", "--depth-source",
                                        "depth_u16"])
    assert missing.exit_code == 2 and "depth_u16" in missing.output and "Traceback" not in missing.output


def test_perfect_prediction_scores_maxf_1_in_bev(real_data: Path) -> None:
    train = real_data / "kitti_road" / "training"
    calib = _calib(train / "calib" / "um_000000.txt")
    label = decode_kitti_road_gt(read_png(train / "gt_image_2" / "um_road_000000.png", mode="rgb"))
    pixel_map = devkit_pixel_map(calib["P2"], calib["R0_rect"], calib["Tr_cam_to_road"], *label.shape)
    gt_bev = to_bev(label, pixel_map, fill=IGNORE)  # the devkit's BEV ground truth of this frame

    def bev_maxf(prob: np.ndarray) -> tuple[float, np.ndarray]:
        counts = threshold_counts(bev_confidence(quantise(prob), calib), gt_bev)
        return kitti_scores(counts)["maxF"], counts

    perfect = (label == 1).astype(np.float32)
    maxf, counts = bev_maxf(perfect)
    assert maxf == pytest.approx(1.0)
    assert np.array_equal(counts, BevScorer()(calib, perfect, label))  # psvnet evaluate's BEV: same transform
    shifted = np.roll(perfect, -8, axis=0)
    assert bev_maxf(shifted)[0] < 0.98
