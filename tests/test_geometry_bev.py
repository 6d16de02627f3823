"""KITTI bird's-eye view: a road-plane point maps to its cell; orientation; sampling; real calib."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from psvdata.geometry import bev_pixel_map, road_homography, to_bev
from psvdata.io import read_png

F, CX, CY, CAM_H = 700.0, 600.0, 180.0, 1.6
P2 = np.array([[F, 0, CX, 0], [0, F, CY, 0], [0, 0, 1, 0]])
R0 = np.eye(3)
# road frame = camera frame shifted down by the camera height: a road point has Y_cam = 1.6
TR_CAM_TO_ROAD = np.array([[1.0, 0, 0, 0], [0, 1, 0, -CAM_H], [0, 0, 1, 0]])
H, W = 375, 1242


def test_road_point_maps_to_expected_cell():
    pm = bev_pixel_map(P2, R0, TR_CAM_TO_ROAD, H, W)
    assert pm.rows.shape == pm.cols.shape == pm.valid.shape == (800, 400)
    # cell (row 519, col 220) has centre X = -10 + 0.05 * 220.5 = 1.025, Z = 46 - 0.05 * 519.5 = 20.025
    x, z = 1.025, 20.025
    u, v = F * x / z + CX, F * CAM_H / z + CY
    assert pm.valid[519, 220]
    assert (pm.rows[519, 220], pm.cols[519, 220]) == (int(np.floor(v + 0.5)), int(np.floor(u + 0.5)))
    np.testing.assert_allclose(road_homography(P2, R0, TR_CAM_TO_ROAD) @ [x, z, 1] / z, [u, v, 1])


def test_orientation_far_row_first_left_column_first():
    pm = bev_pixel_map(P2, R0, TR_CAM_TO_ROAD, H, W)
    mid = 200
    assert pm.valid[0, mid] and pm.valid[-1, mid]
    assert pm.rows[0, mid] < pm.rows[-1, mid]  # row 0 is far (closer to the horizon in the image)
    r = 400
    cols = pm.cols[r][pm.valid[r]]
    assert np.all(np.diff(cols) >= 0) and cols[0] < CX < cols[-1]  # X grows left -> right
    # near corners are outside the image: X = -10 m at Z = 6 m projects to u < 0
    assert not pm.valid[-1, 0] and not pm.valid[-1, -1]
    assert pm.rows[~pm.valid].max() == 0 and pm.cols[~pm.valid].max() == 0


def test_to_bev_samples_nearest_pixel():
    pm = bev_pixel_map(P2, R0, TR_CAM_TO_ROAD, H, W)
    image = np.arange(H * W, dtype=np.int64).reshape(H, W)
    bev = to_bev(image, pm, fill=-1)
    np.testing.assert_array_equal(bev[pm.valid], pm.rows[pm.valid] * W + pm.cols[pm.valid])
    assert (bev[~pm.valid] == -1).all()
    rgb = np.stack([image] * 3, axis=-1)
    assert to_bev(rgb, pm).shape == (800, 400, 3)
    with pytest.raises(ValueError, match=r"to_bev: expected an array of shape \(375, 1242\)"):
        to_bev(np.zeros((10, 10)), pm)


def test_custom_grid_and_errors():
    pm = bev_pixel_map(P2, R0, TR_CAM_TO_ROAD, H, W, x_range=(-5, 5), z_range=(10, 20), res=0.1)
    assert pm.valid.shape == (100, 100)
    with pytest.raises(ValueError, match="BEV grid"):
        bev_pixel_map(P2, R0, TR_CAM_TO_ROAD, H, W, res=0)
    with pytest.raises(ValueError, match=r"Tr_cam_to_road: expected shape"):
        bev_pixel_map(P2, R0, np.eye(2), H, W)


def _calib(path: Path) -> dict[str, np.ndarray]:
    return {line.split(":", 1)[0]: np.array(line.split(":", 1)[1].split(), float)
            for line in path.read_text().splitlines() if ":" in line}


def test_real_calib_and_gt(real_data):
    root = real_data / "kitti_road" / "training"
    calib = _calib(root / "calib" / "um_000000.txt")
    gt = read_png(root / "gt_image_2" / "um_road_000000.png")
    h, w = gt.shape[:2]
    pm = bev_pixel_map(calib["P2"].reshape(3, 4), calib["R0_rect"].reshape(3, 3),
                       calib["Tr_cam_to_road"].reshape(3, 4), h, w)
    assert 0.9 < pm.valid.mean() < 1.0  # only the near corners (wide angles at Z ~ 6 m) fall outside
    assert not pm.valid[-1, 0] and not pm.valid[-1, -1] and pm.valid[0].all()
    road = to_bev(gt[..., 2] > 0, pm)
    # the ego lane straight ahead is road in the BEV
    assert road[600:780, 190:210].mean() > 0.9


def test_geometry_package_imports_its_modules_on_first_use():
    """Importing the BEV grid pulls in neither the triangulation (scipy.spatial) nor the numba kernels;
    the package's names still resolve, and an unknown one is an AttributeError."""
    import subprocess
    import sys

    code = ("import sys; import psvdata.geometry.bev; "
            "print(sorted(m for m in ('psvdata.geometry.densify', 'psvdata.geometry._kernels', 'scipy.spatial') "
            "if m in sys.modules)); "
            "from psvdata.geometry import densify_depth, sne_normals; print(densify_depth.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]", out
    assert out[1] == "psvdata.geometry.densify", out
    import psvdata.geometry as geometry

    with pytest.raises(AttributeError, match="no attribute 'no_such_function'"):
        geometry.no_such_function  # noqa: B018
