"""Property-based tests (hypothesis) of the calibration / camera parsers and the GT decoders (issue 16):
a valid file reads back exactly; any file either reads as a valid calibration or raises a DataError
(never another exception, never a NaN, a non-positive focal length or a non-rotation); decoders map the
table's values exactly and report every value outside it with its pixel count."""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from psvdata.errors import DataError
from psvdata.labels import (
    CITYSCAPES_LABELS,
    IGNORE,
    KITTI_GT_RGB,
    NAVIGABLE,
    NON_NAVIGABLE,
    ORFD_GT_VALUES,
    UnknownLabelError,
    decode_cityscapes_label_ids,
    decode_kitti_road_gt,
    decode_orfd_gt,
)
from psvdata.readers.base import ROTATION_TOLERANCE
from psvdata.readers.cityscapes import EXTRINSIC_KEYS, INTRINSIC_KEYS, read_cityscapes_camera
from psvdata.readers.indoor import CAMERA_KEYS, read_indoor_camera
from psvdata.readers.kitti import CALIB_SHAPES, read_kitti_calib
from psvdata.readers.orfd import read_orfd_calib

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SIZE = (375, 1242)
finite = st.floats(-1e4, 1e4, allow_nan=False)
any_float = st.floats(allow_nan=True, allow_infinity=True)


@st.composite
def rotations(draw) -> np.ndarray:
    """A (3, 3) rotation from a random unit quaternion."""
    q = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
    if np.linalg.norm(q) < 1e-3:
        q = np.array([1.0, 0, 0, 0])
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@st.composite
def kitti_calibs(draw) -> dict[str, np.ndarray]:
    """A valid KITTI road calibration for an image of ``SIZE``."""
    h, w = SIZE
    values = {}
    for key in ("P0", "P1", "P2", "P3"):
        f = draw(st.floats(50, 5000))
        cx, cy = draw(st.floats(w / 2 - w / 5, w / 2 + w / 5)), draw(st.floats(h / 2 - h / 5, h / 2 + h / 5))
        t = np.array(draw(st.lists(finite, min_size=3, max_size=3)))
        values[key] = np.column_stack([[[f, 0, cx], [0, f, cy], [0, 0, 1]], t])
    values["R0_rect"] = draw(rotations())
    for key in ("Tr_velo_to_cam", "Tr_imu_to_velo", "Tr_cam_to_road"):
        values[key] = np.column_stack([draw(rotations()), draw(st.lists(finite, min_size=3, max_size=3))])
    return values


def _kitti_text(values: dict[str, np.ndarray]) -> str:
    return "".join(f"{k}: " + " ".join(repr(float(x)) for x in np.ravel(v)) + "\n" for k, v in values.items())


FOLDER = Path(tempfile.mkdtemp(prefix="psvnet-hypothesis-"))  # one file per name, rewritten by each example


def _write(text: str, name: str = "calib.txt") -> Path:
    (FOLDER / name).write_text(text)
    return FOLDER / name


def teardown_module() -> None:
    shutil.rmtree(FOLDER, ignore_errors=True)


def _assert_valid_pinhole(K: np.ndarray) -> None:
    assert np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0


def _assert_rotation(R: np.ndarray) -> None:
    assert np.abs(R.T @ R - np.eye(3)).max() <= ROTATION_TOLERANCE and np.linalg.det(R) > 0


@SETTINGS
@given(kitti_calibs())
def test_kitti_calib_reads_back_exactly(values: dict[str, np.ndarray]) -> None:
    calib = read_kitti_calib(_write(_kitti_text(values)), require_road=True, image_shape=SIZE)
    for key in CALIB_SHAPES:
        np.testing.assert_array_equal(getattr(calib, key), values[key])


@SETTINGS
@given(kitti_calibs(), st.sampled_from(sorted(CALIB_SHAPES)), st.integers(0, 11),
       st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -3.0, 1e6]))
def test_kitti_calib_with_one_bad_number(values, key, position, bad) -> None:
    values = {k: v.copy() for k, v in values.items()}
    flat = values[key].reshape(-1)
    flat[position % flat.size] = bad
    path = _write(_kitti_text(values))
    try:
        calib = read_kitti_calib(path, require_road=True, image_shape=SIZE)
    except DataError as exc:
        assert exc.path == path
        return
    # accepted: then it is still a valid calibration (e.g. a translation or an off-diagonal zero was hit)
    for k in ("P0", "P1", "P2", "P3"):
        _assert_valid_pinhole(getattr(calib, k)[:, :3])
    for k in ("R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo", "Tr_cam_to_road"):
        _assert_rotation(getattr(calib, k)[:, :3])
    assert all(np.isfinite(getattr(calib, k)).all() for k in CALIB_SHAPES)


@SETTINGS
@given(st.text(alphabet=st.characters(codec="utf-8"), max_size=300))
def test_calib_parsers_never_fail_otherwise(text: str) -> None:
    path = _write(text)
    for read in (lambda p: read_kitti_calib(p, require_road=True), read_orfd_calib):
        with pytest.raises(DataError):
            read(path)  # random text is never a complete calibration


@SETTINGS
@given(rotations(), st.floats(50, 5000), st.floats(50, 5000), st.floats(-1e3, 1e3),
       st.sampled_from([None, np.nan, np.inf, 0.0, -1.0]), st.integers(0, 8))
def test_orfd_calib_valid_or_named_error(R, fx, fy, shift, bad, position) -> None:
    K = np.array([[fx, 0, 640 + shift / 10], [0, fy, 360 + shift / 20], [0, 0, 1]])
    if bad is not None:
        K.reshape(-1)[position] = bad
    RT = np.eye(4)
    RT[:3, :3], RT[:3, 3] = R, shift
    text = (f"cam_K: {' '.join(map(repr, K.ravel().tolist()))}\ncam_RT: {' '.join(map(repr, RT.ravel().tolist()))}\n"
            f"lidar_R: {' '.join(map(repr, R.ravel().tolist()))}\nlidar_T: 0 0 0\n")
    path = _write(text)
    try:
        calib = read_orfd_calib(path, image_shape=(720, 1280))
    except DataError as exc:
        assert exc.path == path and bad is not None
        return
    _assert_valid_pinhole(calib.cam_K)
    _assert_rotation(calib.cam_RT[:3, :3])
    np.testing.assert_array_equal(calib.cam_K, K)


json_values = st.one_of(st.none(), st.booleans(), any_float, st.integers(-10, 10_000), st.text(max_size=5),
                        st.lists(st.integers(), max_size=2))


@SETTINGS
@given(st.dictionaries(st.sampled_from(EXTRINSIC_KEYS + INTRINSIC_KEYS), json_values),
       st.sampled_from([1.0, 0.5]))
def test_cityscapes_camera_valid_or_named_error(overrides, scale) -> None:
    extrinsic = {"baseline": 0.209, "pitch": 0.038, "roll": 0.0, "yaw": -0.02, "x": 1.7, "y": 0.1, "z": 1.22}
    intrinsic = {"fx": 2262.5, "fy": 2265.3, "u0": 1096.98, "v0": 513.137}
    for key, value in overrides.items():
        (extrinsic if key in EXTRINSIC_KEYS else intrinsic)[key] = value
    path = _write(json.dumps({"extrinsic": extrinsic, "intrinsic": intrinsic}), "camera.json")
    try:
        cam = read_cityscapes_camera(path, image_shape=(int(1024 * scale), int(2048 * scale)))
    except DataError as exc:
        assert exc.path == path
        return
    _assert_valid_pinhole(cam.K)
    h, w = int(1024 * scale), int(2048 * scale)
    assert abs(cam.u0 - (w - 1) / 2) <= w / 4 and abs(cam.v0 - (h - 1) / 2) <= h / 4  # never a half-size image
    assert cam.baseline > 0 and all(np.isfinite(getattr(cam, k)) for k in EXTRINSIC_KEYS)


@SETTINGS
@given(st.dictionaries(st.sampled_from(CAMERA_KEYS + ("camera_height_m", "camera_pitch_rad")), json_values))
def test_indoor_camera_valid_or_named_error(overrides) -> None:
    data = {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "depth_scale": 1000.0, **overrides}
    path = _write(json.dumps(data), "camera.json")
    try:
        cam = read_indoor_camera(path, image_shape=(480, 640))
    except DataError as exc:
        assert exc.path == path
        return
    _assert_valid_pinhole(cam.K)
    assert cam.depth_scale > 0 and np.isfinite(cam.depth_scale)
    for key in ("camera_height_m", "camera_pitch_rad"):
        assert getattr(cam, key) is None or np.isfinite(getattr(cam, key))


def _table_image(draw, table: list, shape: tuple[int, ...]) -> np.ndarray:
    index = draw(hnp.arrays(np.int64, shape, elements=st.integers(0, len(table) - 1)))
    return np.asarray(table, np.uint8)[index]


@SETTINGS
@given(st.data(), st.tuples(st.integers(1, 6), st.integers(1, 6)))
def test_kitti_decoder(data, shape) -> None:
    gt = _table_image(data.draw, list(KITTI_GT_RGB), shape)
    label = decode_kitti_road_gt(gt)
    expected = np.select([np.all(gt == (255, 0, 255), -1), np.all(gt == (255, 0, 0), -1)], [NAVIGABLE, NON_NAVIGABLE],
                         IGNORE)
    np.testing.assert_array_equal(label, expected)
    bad = data.draw(hnp.arrays(bool, shape))
    colour = data.draw(st.tuples(*[st.integers(0, 255)] * 3).filter(lambda c: c not in KITTI_GT_RGB))
    gt[bad] = colour
    if bad.any():
        with pytest.raises(UnknownLabelError) as info:
            decode_kitti_road_gt(gt)
        assert info.value.values == [str(colour)] and info.value.counts == [int(bad.sum())]
    np.testing.assert_array_equal(decode_kitti_road_gt(gt, unknown="ignore"), np.where(bad, IGNORE, expected))


@SETTINGS
@given(st.data(), st.tuples(st.integers(1, 6), st.integers(1, 6)), st.booleans())
def test_cityscapes_and_orfd_decoders(data, shape, option) -> None:
    ids = _table_image(data.draw, [lab.id for lab in CITYSCAPES_LABELS], shape)
    grey = _table_image(data.draw, list(ORFD_GT_VALUES), shape)
    for decode, image, table, kwargs in (
            (decode_cityscapes_label_ids, ids, [lab.id for lab in CITYSCAPES_LABELS], {"ignore_void": option}),
            (decode_orfd_gt, grey, list(ORFD_GT_VALUES), {"ignore_sky": option})):
        expected = decode(image, **kwargs)
        assert set(np.unique(expected)) <= {NAVIGABLE, NON_NAVIGABLE, IGNORE}
        bad = data.draw(hnp.arrays(bool, shape))
        value = data.draw(st.integers(0, 255).filter(lambda v, t=table: v not in t))
        broken = image.copy()
        broken[bad] = value
        if bad.any():
            with pytest.raises(UnknownLabelError) as info:
                decode(broken, **kwargs)
            assert info.value.values == [str(value)] and info.value.counts == [int(bad.sum())]
        np.testing.assert_array_equal(decode(broken, unknown="ignore", **kwargs), np.where(bad, IGNORE, expected))
