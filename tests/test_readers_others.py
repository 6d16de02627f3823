"""Cityscapes, ORFD and INDOOR readers on tiny trees and the real ORFD files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from tinytrees import write_tiny_cityscapes, write_tiny_indoor, write_tiny_orfd

from psvdata.errors import DataError
from psvdata.labels import IGNORE, NAVIGABLE
from psvdata.readers.cityscapes import Cityscapes
from psvdata.readers.indoor import Indoor
from psvdata.readers.orfd import Orfd


def test_cityscapes_tiny(tmp_path):
    root = write_tiny_cityscapes(tmp_path / "c", cities=("bochum", "aachen"), n_per_city=2)
    reader = Cityscapes(root)
    frames = reader.frames("train")
    assert [f.frame for f in frames] == ["aachen_000000_000019", "aachen_000001_000020", "bochum_000000_000019",
                                         "bochum_000001_000020"]
    assert [f.frame for f in Cityscapes(root, cities=("bochum",)).frames("val")][0].startswith("bochum")
    f = frames[0]
    cam = f.camera()
    assert cam.baseline == pytest.approx(0.209313) and cam.z == pytest.approx(1.22)
    assert cam.K[0, 0] == cam.fx and cam.K[1, 2] == cam.v0
    assert frames[2].camera().fx != cam.fx  # calibration is per city / per frame
    assert f.disparity().dtype == np.uint16
    label = f.label(f.image().shape)
    assert label[-2, 64] == NAVIGABLE and label[-2, 2] == 0 and label[-1, 64] == 0
    assert f.label(ignore_void=True)[-1, 64] == IGNORE  # ego vehicle (id 1)
    assert reader.frames("test") == [] and reader.orphans("train") == []
    (f.image_path).unlink()
    assert len(reader.orphans("train")) == 3


def test_cityscapes_bad_camera_and_layout(tmp_path):
    root = write_tiny_cityscapes(tmp_path / "c", cities=("aachen",))
    f = Cityscapes(root).frames("train")[0]
    data = json.loads(f.camera_path.read_text())
    del data["extrinsic"]["baseline"]
    f.camera_path.write_text(json.dumps(data))
    with pytest.raises(DataError, match="camera.json: expected a finite number extrinsic.baseline, found 'no such "):
        f.camera()
    f.camera_path.write_text("{oops")
    with pytest.raises(DataError, match="valid JSON"):
        f.camera()
    with pytest.raises(DataError, match="Cityscapes tree"):
        Cityscapes(tmp_path)


def test_orfd_real_calib_and_depth(real_data):
    reader = Orfd(real_data / "orfd")
    frames = reader.frames("testing")
    assert [f.frame for f in frames][:2] == ["y0613_1242_1623721491895", "y0613_1242_1623721491991"]
    assert len(frames) == 6 and reader.frames("training") == []
    calib = frames[0].calib()
    np.testing.assert_allclose(calib.cam_K, [[1487.752825, 0, 625.011716], [0, 1471.063437, 376.483801], [0, 0, 1]])
    assert calib.cam_RT.shape == (4, 4) and calib.cam_RT[3].tolist() == [0, 0, 0, 1]
    assert calib.lidar_R[0, 0] == pytest.approx(-0.996479) and calib.lidar_T.tolist() == [0, 0, 0]
    depth = frames[0].depth()
    assert depth.shape == (720, 1280) and depth.dtype == np.float32
    raw = cv2.imread(str(frames[0].dense_depth_path), -1)
    np.testing.assert_array_equal(depth, raw.astype(np.float32) / 256)
    assert 0.5 < (depth > 0).mean() and depth.max() < 256


def test_orfd_real_gt_samples_flat_folder(real_data):
    reader = Orfd(real_data / "orfd_gt_samples")
    assert reader.splits == ("flat",)
    frames = reader.frames("flat")
    assert [f.frame for f in frames] == [f"orfd_gt_samples_sample{i}" for i in range(1, 6)]
    for f in frames:
        raw = cv2.imread(str(f.gt_path), -1)
        assert set(np.unique(raw)) <= {0, 128, 255} and 255 in raw
        label = f.label(f.image().shape)
        np.testing.assert_array_equal(label, (raw == 255).astype(np.uint8))
        sky = f.label(ignore_sky=True)
        assert np.array_equal(sky == IGNORE, raw == 128)


def test_orfd_tiny_and_bad_calib(tmp_path):
    root = write_tiny_orfd(tmp_path / "o", sequences={"training": ("b", "a"), "testing": ("c",)})
    reader = Orfd(root)
    assert [f.sequence for f in reader.frames("training")] == ["a", "a", "b", "b"]
    f = reader.frames("testing")[0]
    assert f.lidar().shape == (500, 5) and f.sparse_depth().max() > 0
    assert f.depth().max() == pytest.approx(25.0)
    f.calib_path.write_text(f.calib_path.read_text().replace("cam_K", "cam_X"))
    with pytest.raises(DataError, match="missing key cam_K"):
        f.calib()
    with pytest.raises(DataError, match="ORFD tree"):
        Orfd(tmp_path)


def test_indoor_tiny_and_bad_camera(tmp_path):
    root = write_tiny_indoor(tmp_path / "i", sequences=("b", "a"), n_per_seq=2)
    frames = Indoor(root).frames()
    assert [f.frame for f in frames] == ["a_000000", "a_000001", "b_000000", "b_000001"]
    cam = frames[0].camera()
    assert cam.depth_scale == 1000 and cam.camera_height_m == 0.8
    depth = frames[0].depth(cam.depth_scale)
    assert depth.max() == pytest.approx(5.0) and depth.min() > 0
    data = json.loads(frames[0].camera_path.read_text())
    data["fx"] = 0
    frames[0].camera_path.write_text(json.dumps(data))
    with pytest.raises(DataError, match="a positive finite number 'fx', found 0"):
        frames[0].camera()
    with pytest.raises(DataError, match="INDOOR tree"):
        Indoor(tmp_path / "i" / "a")
