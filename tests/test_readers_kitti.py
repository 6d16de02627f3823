"""KITTI road reader: calib parser, velodyne scans, road GT, tree listing (tiny trees + real files)."""

from __future__ import annotations

import numpy as np
import pytest
from tinytrees import kitti_calib_text, write_tiny_kitti

from psvdata.errors import DataError
from psvdata.io import read_png
from psvdata.labels import IGNORE, NAVIGABLE, NON_NAVIGABLE
from psvdata.readers import DATASETS, get_reader
from psvdata.readers.kitti import KittiRoad, read_kitti_calib, read_velodyne


def test_registry_names_and_unknown():
    assert DATASETS == ("kitti", "cityscapes", "orfd", "indoor")
    assert get_reader("kitti") is KittiRoad
    with pytest.raises(ValueError, match="unknown dataset 'kity'.*kitti"):
        get_reader("kity")


def test_real_road_gt_colours_and_classes(real_data):
    reader = KittiRoad(real_data / "kitti_road")
    frames = reader.frames("training")
    assert [f.frame for f in frames] == ["um_000000", "um_000001"]
    for f in frames:
        image = f.image()
        gt = read_png(f.gt_path)
        colours = {tuple(c) for c in np.unique(gt.reshape(-1, 3), axis=0)}
        assert colours == {(255, 0, 255), (255, 0, 0), (0, 0, 0)}
        label = f.label(image.shape)
        assert label.shape == image.shape[:2]
        assert np.array_equal(label == NAVIGABLE, (gt == (255, 0, 255)).all(-1))
        assert np.array_equal(label == NON_NAVIGABLE, (gt == (255, 0, 0)).all(-1))
        assert np.array_equal(label == IGNORE, (gt == 0).all(-1))
        h, w = label.shape
        assert label[h - 12, w // 2] == NAVIGABLE  # road in front of the car
        assert label[0, 0] == NON_NAVIGABLE  # the sky is evaluated as non-road
        assert 0.1 < (label == NAVIGABLE).mean() < 0.5
        assert 0.005 < (label == IGNORE).mean() < 0.03  # a few excluded patches (left side, mid rows)


def test_real_calib_road_and_object(real_data):
    calib = read_kitti_calib(real_data / "kitti_road/training/calib/um_000000.txt", require_road=True)
    assert calib.P2.shape == (3, 4) and calib.R0_rect.shape == (3, 3)
    assert calib.P2[0, 0] == pytest.approx(721.5377) and calib.P2[1, 2] == pytest.approx(172.854)
    assert calib.P2[2, 3] == pytest.approx(2.745884e-03)
    assert calib.Tr_velo_to_cam[2, 3] == pytest.approx(-0.2717806)
    height, pitch = calib.camera_height_pitch()
    assert height == pytest.approx(1.597134401910)
    assert pitch == pytest.approx(np.arcsin(-1.111504746388e-02))
    np.testing.assert_array_equal(calib.K, calib.P2[:, :3])
    obj = read_kitti_calib(real_data / "kitti_object/training/calib/000000.txt")  # 7 keys + blank line
    assert obj.Tr_cam_to_road is None and obj.camera_height_pitch() is None
    assert obj.P2[0, 0] == pytest.approx(707.0493)
    with pytest.raises(DataError, match="000000.txt.*missing key Tr_cam_to_road"):
        read_kitti_calib(real_data / "kitti_object/training/calib/000000.txt", require_road=True)


def test_real_scan_projects_through_its_calib(real_data):
    from psvdata.geometry.projection import lidar_to_depth

    for stem in ("000000", "000001", "000002"):
        scan = read_velodyne(real_data / f"kitti_object/training/velodyne/{stem}.bin")
        size = (real_data / f"kitti_object/training/velodyne/{stem}.bin").stat().st_size
        assert scan.dtype == np.float32 and scan.shape == (size // 16, 4)
        calib = read_kitti_calib(real_data / f"kitti_object/training/calib/{stem}.txt")
        h, w = read_png(real_data / f"kitti_object/training/image_2/{stem}.png").shape[:2]
        depth = lidar_to_depth(scan, calib.P2, calib.R0_rect, calib.Tr_velo_to_cam, h, w)
        assert 0.03 < (depth > 0).mean() < 0.06
        assert 0 < depth[depth > 0].min() and depth.max() <= 90


def test_real_depth_u16(real_data):
    frame = KittiRoad(real_data / "kitti_road").frames("testing")[0]
    depth = frame.depth_u16()
    assert depth.shape == (375, 1242) and depth.dtype == np.float32
    assert depth[:150].max() == 0 and depth.max() == pytest.approx(65.535)


def test_calib_missing_key_and_bad_lines(tmp_path):
    text = kitti_calib_text()
    path = tmp_path / "c.txt"
    path.write_text("\n".join(line for line in text.splitlines() if not line.startswith("Tr_velo_to_cam")))
    with pytest.raises(DataError, match=r"c\.txt: .*missing key Tr_velo_to_cam"):
        read_kitti_calib(path)
    path.write_text(text.replace("P2: 7.", "P2: x."))
    with pytest.raises(DataError, match="line 3"):
        read_kitti_calib(path)
    path.write_text(text.replace("R0_rect: ", "R0_rect: 1.0 "))
    with pytest.raises(DataError, match="9 values for R0_rect"):
        read_kitti_calib(path)
    with pytest.raises(DataError, match="no such file"):
        read_kitti_calib(tmp_path / "none.txt")


def test_velodyne_bad_sizes_and_nan(tmp_path):
    path = tmp_path / "s.bin"
    path.write_bytes(b"\0" * 20)
    with pytest.raises(DataError, match="multiple of 16 bytes.*found 20 bytes"):
        read_velodyne(path)
    path.write_bytes(b"")
    with pytest.raises(DataError, match="at least one point.*0 bytes"):
        read_velodyne(path)
    np.array([[1, 2, np.nan, 0], [1, 2, 3, 0]], "<f4").tofile(path)
    with pytest.raises(DataError, match="1 points with NaN"):
        read_velodyne(path)
    np.array([[1, 2, 3, 0.5]], "<f4").tofile(path)
    np.testing.assert_array_equal(read_velodyne(path), [[1, 2, 3, 0.5]])


def test_tiny_tree_listing_filter_and_orphans(tmp_path):
    root = write_tiny_kitti(tmp_path / "k", n_per_cat=2, categories=("um", "umm", "uu"))
    reader = KittiRoad(root)
    assert [f.frame for f in reader.frames("training")] == ["um_000000", "um_000001", "umm_000000", "umm_000001"]
    assert [f.category for f in KittiRoad(root, categories=None).frames("training")].count("uu") == 2
    assert [f.frame for f in reader.frames("testing")] == ["um_000000", "umm_000000"]
    assert reader.frames("testing")[0].gt_path is None
    assert reader.orphans("training") == []
    (root / "training/image_2/um_000001.png").unlink()
    orphans = sorted(p.name for p in reader.orphans("training"))
    assert orphans == ["um_000001.bin", "um_000001.txt", "um_road_000001.png"]
    frame = reader.frames("training")[0]
    assert frame.calib().Tr_cam_to_road is not None and frame.scan().shape[1] == 4
    with pytest.raises(ValueError, match="split"):
        reader.frames("train")


def test_gt_size_mismatch(tmp_path):
    import cv2

    root = write_tiny_kitti(tmp_path / "k", n_per_cat=1, categories=("um",))
    gt_path = root / "training/gt_image_2/um_road_000000.png"
    cv2.imwrite(str(gt_path), np.zeros((10, 20, 3), np.uint8))
    frame = KittiRoad(root).frames("training")[0]
    with pytest.raises(DataError, match=r"um_road_000000\.png: expected a road GT of the image's size 64x200.*10x20"):
        frame.label(frame.image().shape)


def test_root_errors(tmp_path):
    with pytest.raises(DataError, match="no such directory"):
        KittiRoad(tmp_path / "missing")
    (tmp_path / "flat").mkdir()
    (tmp_path / "flat/image_2").mkdir()
    with pytest.raises(DataError, match="a KITTI road tree .*found entries \\['image_2'\\]"):
        KittiRoad(tmp_path / "flat")
    with pytest.raises(DataError, match="categories"):
        KittiRoad(write_tiny_kitti(tmp_path / "k", n_per_cat=1), categories=("xx",))


def test_tiny_calib_text_parses_like_real(tmp_path, real_data):
    (tmp_path / "c.txt").write_text(kitti_calib_text())
    ours = read_kitti_calib(tmp_path / "c.txt", require_road=True)
    real = read_kitti_calib(real_data / "kitti_road/training/calib/um_000000.txt", require_road=True)
    for key in ("P2", "R0_rect", "Tr_velo_to_cam", "Tr_cam_to_road"):
        np.testing.assert_allclose(getattr(ours, key), getattr(real, key), rtol=1e-6, atol=1e-9)
