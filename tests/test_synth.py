"""psvdata.synth: the ray caster on analytic cases; the KITTI road tree in its real format, checked
against its reader, ``psvdata check`` / convert and the exact truth (issue 3 item 9)."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

from psvdata.io import read_png
from psvdata.labels import decode_kitti_road_gt
from psvdata.synth.camera import Pinhole
from psvdata.synth.kitti import KittiSynthConfig, make_kitti_frame, synth_kitti
from psvdata.synth.raycast import DirectionBins, Scene

KITTI_SMALL = dict(frames=1, test_frames=1, width=414, height=125, seed=7)


def tree_digest(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under ``root``."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def angle_deg(a: np.ndarray, b: np.ndarray, *, signed: bool = True) -> np.ndarray:
    """Angles in degrees between unit vectors stacked on axis 0 ((3, ...) arrays)."""
    with np.errstate(invalid="ignore", divide="ignore"):  # zero vectors (no surface) give NaN, never < x
        dot = np.sum(a * b, axis=0) / (np.linalg.norm(a, axis=0) * np.linalg.norm(b, axis=0))
    return np.degrees(np.arccos(np.clip(dot if signed else np.abs(dot), -1.0, 1.0)))


@pytest.fixture(scope="module")
def kitti_tree(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("kitti")
    synth_kitti(KittiSynthConfig(**KITTI_SMALL), root / "raw", root / "truth", progress=False)
    return root / "raw", root / "truth"


# --- ray caster, analytic cases ------------------------------------------------------------------
def test_raycast_primitives_analytic() -> None:
    scene = Scene()
    scene.bands([-2.0, 2.0], [0.15, 0.0, 0.15], [1, 0, 1], curb_material=2)
    scene.box((10.0, -1.0, 0.0), (12.0, 1.0, 1.5), 3)
    scene.ellipsoid((0.0, 0.0, 10.0), (1.0, 1.0, 2.0), 4)
    scene.cylinder(0.0, 5.0, 0.5, 0.0, 3.0, 5)
    o = np.array([0.0, 0.0, 1.0])
    dirs = np.array([[0.0, 0.0, -1.0],  # road below: t = 1, normal up
                     [1.0, 0.0, 0.0],  # box front face at x = 10: t = 10, normal -x
                     [0.0, 0.0, 1.0],  # ellipsoid bottom at z = 8: t = 7, normal -z
                     [0.0, 1.0, 0.0],  # curb face at y = 2 is below z = 1 -> cylinder at y = 4.5
                     [0.0, 1.0, -0.9 / 2.0],  # hits the curb face y = 2 at z = 0.1
                     [0.0, 3.0, -1.0 + 0.15]])  # lands on the sidewalk (z = 0.15) at y = 3
    hits = scene.cast(o, dirs)
    np.testing.assert_allclose(hits.t, [1.0, 10.0, 7.0, 4.5, 2.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(hits.normal[:4], [[0, 0, 1], [-1, 0, 0], [0, 0, -1], [0, -1, 0]], atol=1e-9)
    np.testing.assert_array_equal(hits.material, [0, 3, 4, 5, 2, 1])
    np.testing.assert_allclose(hits.normal[4], [0, -1, 0])
    miss = scene.cast(o, np.array([[-1.0, 0.0, 0.5]]))
    assert not miss.hit[0] and np.isinf(miss.t[0])


def test_heightfield_plane_and_slope() -> None:
    scene = Scene()
    xs = np.arange(0, 41) * 0.5
    z = np.tile(0.1 * xs, (21, 1))  # plane z = 0.1 x, rising along x
    scene.heightfield(0.0, -5.0, 0.5, z, 0, t_max=100.0)
    o = np.array([0.0, 0.0, 2.0])
    d = np.array([[1.0, 0.0, -0.2], [1.0, 0.3, -0.5]])
    hits = scene.cast(o, d)
    # 2 - 0.2 t = 0.1 t -> t = 6.667; 2 - 0.5 t = 0.1 t -> t = 3.333
    np.testing.assert_allclose(hits.t, [2 / 0.3, 2 / 0.6], rtol=1e-4)
    expect = np.array([-0.1, 0.0, 1.0]) / np.sqrt(1.01)
    np.testing.assert_allclose(hits.normal, [expect, expect], atol=1e-6)


def test_direction_bins_never_miss() -> None:
    rng = np.random.default_rng(0)
    unit = rng.normal(size=(20000, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    bins = DirectionBins(unit)
    for _ in range(30):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        half = rng.uniform(0.001, 0.5)
        truth = set(np.flatnonzero(unit @ axis >= np.cos(half)))
        assert truth <= set(bins.cone(axis, half).tolist())


def test_camera_depth_is_z() -> None:
    K = np.array([[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]])
    R = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])  # looking along world x
    cam = Pinhole(K, 64, 48, R, -R @ np.array([0.0, 0.0, 0.0]))
    scene = Scene()
    scene.box((5.0, -50.0, -50.0), (6.0, 50.0, 50.0), 0)
    hits = cam.render(scene)
    np.testing.assert_allclose(hits.t, 5.0)  # a fronto-parallel wall: Z = 5 at every pixel


# --- KITTI ---------------------------------------------------------------------------------------
def test_kitti_tree_layout_and_formats(kitti_tree, real_data) -> None:
    raw, truth = kitti_tree
    names = {p.relative_to(raw).as_posix() for p in raw.rglob("*") if p.is_file() and not p.name.startswith(".")}
    for cat in ("um", "umm", "uu"):
        for sub, suffix in (("image_2", ".png"), ("calib", ".txt"), ("velodyne", ".bin")):
            assert f"training/{sub}/{cat}_000000{suffix}" in names
            assert f"testing/{sub}/{cat}_000000{suffix}" in names
        assert f"training/gt_image_2/{cat}_road_000000.png" in names
    assert not any(n.startswith("testing/gt_image_2") for n in names)
    real = (real_data / "kitti_road/training/calib/um_000000.txt").read_text().splitlines()
    ours = (raw / "training/calib/um_000000.txt").read_text().splitlines()
    assert [line.split(":")[0] for line in ours] == [line.split(":")[0] for line in real]
    number = r"-?\d\.\d{12}e[+-]\d\d"
    for a, b in zip(real, ours, strict=True):
        assert len(a.split()) == len(b.split())
        assert re.fullmatch(rf"\w+:( {number})+", b), b
    gt = read_png(raw / "training/gt_image_2/um_road_000000.png")
    colours = {tuple(c) for c in np.unique(gt.reshape(-1, 3), axis=0)}
    assert colours <= {(255, 0, 255), (255, 0, 0), (0, 0, 0)} and (255, 0, 255) in colours
    assert gt.shape == (125, 414, 3)
    scan = np.fromfile(raw / "training/velodyne/um_000000.bin", dtype="<f4").reshape(-1, 4)
    assert 60000 < scan.shape[0] < 140000
    assert np.all((scan[:, 3] >= 0) & (scan[:, 3] <= 1))
    label = read_png(truth / "training/um_000000_label.png", mode="gray")
    np.testing.assert_array_equal(label, decode_kitti_road_gt(gt))


def test_kitti_check_and_convert(kitti_tree, tmp_path) -> None:
    check = pytest.importorskip("psvdata.check")
    convert = pytest.importorskip("psvdata.convert")
    raw, _ = kitti_tree
    cfg = convert.make_config("kitti", {"categories": ["um", "umm", "uu"], "include_testing": True})
    report = check.check_raw("kitti", raw, cfg, progress=False)
    assert report.ok, report.format()
    result = convert.convert("kitti", raw, tmp_path / "prepared", cfg, progress=False)
    assert result.written == 6 and not result.skipped


def test_kitti_calib_consistent_with_geometry(kitti_tree) -> None:
    """Road pixels back-projected with the written calib lie on the road plane of Tr_cam_to_road, and
    raised curbs exist next to them in um / umm (labels agree with geometry)."""
    from psvdata.readers.kitti import read_kitti_calib

    raw, truth = kitti_tree
    for cat in ("um", "umm", "uu"):
        calib = read_kitti_calib(raw / f"training/calib/{cat}_000000.txt", require_road=True)
        depth = np.load(truth / f"training/{cat}_000000_depth.npy")
        label = read_png(truth / f"training/{cat}_000000_label.png", mode="gray")
        normals = np.load(truth / f"training/{cat}_000000_normals.npy")
        h, w = depth.shape
        K = calib.P2[:, :3]
        t_prime = np.linalg.solve(K, calib.P2[:, 3])
        v, u = np.mgrid[0:h, 0:w]
        rays = np.stack([u, v, np.ones_like(u)], 0).reshape(3, -1).astype(float)
        X_c2 = np.linalg.solve(K, rays) * depth.reshape(1, -1)
        X_c0 = calib.R0_rect.T @ (X_c2 - t_prime[:, None])
        road_xyz = calib.Tr_cam_to_road[:, :3] @ X_c0 + calib.Tr_cam_to_road[:, 3:]
        height = -road_xyz[1].reshape(h, w)
        road = label == 1
        assert road.sum() > 500
        assert np.abs(height[road]).max() < 0.005, cat
        up_cam = calib.R0_rect @ calib.Tr_cam_to_road[:, :3].T @ np.array([0.0, -1.0, 0.0])
        assert np.median(angle_deg(normals[:, road], up_cam[:, None])) < 0.05
        flat = angle_deg(normals, up_cam[:, None, None]) < 1
        ground_nonroad = (label == 0) & (depth > 0) & (depth < 30) & flat & (height < 0.5)
        if cat == "uu":  # sidewalk / verge coplanar with the road (grass bumps: a few cm RMS)
            assert np.median(np.abs(height[ground_nonroad])) < 0.05
        else:
            assert np.median(height[ground_nonroad]) > 0.09


def test_kitti_sne_and_scan_match_truth(tmp_path) -> None:
    """Full-size frame: SNE on the exact depth matches the exact normals; the simulated scan projected
    with the written calib matches the exact depth at the hit pixels within the noise model."""
    normals_mod = pytest.importorskip("psvdata.geometry.normals")
    projection = pytest.importorskip("psvdata.geometry.projection")
    cfg = KittiSynthConfig(seed=3)
    frame = make_kitti_frame(cfg, "training", "um", 0)
    depth, exact = frame.view.depth, frame.view.normals
    assert depth.shape == (375, 1242)
    K = frame.calib.P2[:, :3]
    sne = np.asarray(normals_mod.sne_normals(depth, K, horizon_mask=True))
    valid = (depth > 0) & ~np.all(sne == np.array([0, 0, -1.0])[:, None, None], axis=0)
    assert valid.mean() > 0.4
    err = angle_deg(sne[:, valid], exact[:, valid], signed=False)
    assert np.median(err) < 1.0
    # Scan vs exact depth: tolerance = 4 sigma of the range noise + the depth change over the half pixel
    # by which a point misses its pixel centre (from the exact depth's local gradient; bumpy grass
    # curves within a pixel, which the linear model misses: 96.9% of the hits here).
    sparse = projection.lidar_to_depth(frame.scan, frame.calib.P2, frame.calib.R0_rect,
                                       frame.calib.Tr_velo_to_cam, 375, 1242)
    hit = (sparse > 0) & (depth > 0)
    gv, gu = np.gradient(depth.astype(float))
    tol = 4 * cfg.lidar_sigma_m + 0.5 * (np.abs(gu) + np.abs(gv))
    diff = sparse - depth
    assert hit.sum() > 15000
    assert np.mean(np.abs(diff[hit]) <= tol[hit]) > 0.96
    assert abs(np.median(diff[hit])) < cfg.lidar_sigma_m
    near = hit & (depth < 15) & (np.abs(gu) + np.abs(gv) < 0.01)
    resid = diff[near]
    robust_sigma = 1.4826 * np.median(np.abs(resid - np.median(resid)))
    assert near.sum() > 200 and robust_sigma == pytest.approx(cfg.lidar_sigma_m, rel=0.35)


def test_kitti_deterministic_for_seed_regardless_of_jobs(tmp_path, kitti_tree) -> None:
    raw, truth = kitti_tree
    synth_kitti(KittiSynthConfig(**{**KITTI_SMALL, "jobs": 2}), tmp_path / "raw", tmp_path / "truth", progress=False)
    assert tree_digest(tmp_path / "raw") == tree_digest(raw)
    assert tree_digest(tmp_path / "truth") == tree_digest(truth)
    synth_kitti(KittiSynthConfig(**{**KITTI_SMALL, "seed": 8, "categories": ("um",), "test_frames": 0}),
                tmp_path / "other", None, progress=False)
    a = (raw / "training/image_2/um_000000.png").read_bytes()
    b = (tmp_path / "other/training/image_2/um_000000.png").read_bytes()
    assert a != b


@pytest.mark.parametrize("style", ["um", "umm", "uu", "cityscapes"])
def test_no_car_stands_in_the_ego_lane(style) -> None:
    """Parked and moving cars leave the ego vehicle's corridor (|y| < 0.9 m + margin, x < 10 m) free."""
    from psvdata.synth.shading import mat
    from psvdata.synth.urban import street_scene
    for seed in range(40):
        scene, street = street_scene(np.random.default_rng(seed), style)
        for obj in scene.objects:
            if obj.kind != "box" or obj.material != mat("car"):
                continue
            lo, hi = obj.params["lo"], obj.params["hi"]
            in_corridor = hi[1] > street.ego_y - 1.0 and lo[1] < street.ego_y + 1.0
            assert not (in_corridor and lo[0] < 10.0), (style, seed, lo, hi)


def test_rough_band_hits_lie_on_the_bumpy_surface() -> None:
    """Band 1 of three is bumpy: its hits are on h + a * waves(x, y) with the analytic normal; the flat
    bands beside it keep exact hits on their planes."""
    from psvdata.synth.raycast import Waves
    waves = Waves.random(np.random.default_rng(0))
    scene = Scene()
    scene.bands([-2.0, 2.0], [0.1, 0.0, 0.1], [1, 2, 3], 4, roughness=[0.0, 0.03, 0.0], waves=waves)
    rng = np.random.default_rng(1)
    dirs = np.stack([rng.uniform(2.0, 30.0, 4000), rng.uniform(-8.0, 8.0, 4000), np.full(4000, -1.65)], 1)
    origin = np.array([0.0, 0.0, 1.65])
    hits = scene.cast(origin, dirs)
    p = origin + hits.t[:, None] * dirs
    rough = hits.material == 2
    assert 0.2 < rough.mean() < 0.9
    z = 0.03 * waves(p[rough, :2])
    assert np.abs(p[rough, 2] - z).max() < 2e-3
    g = waves.gradient(p[rough, :2]) * 0.03
    expected = np.stack([-g[:, 0], -g[:, 1], np.ones(rough.sum())], 1)
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    assert np.median(angle_deg(hits.normal[rough].T, expected.T, signed=False)) < 0.5
    up = np.broadcast_to([0.0, 0.0, 1.0], expected.shape)
    assert np.median(angle_deg(hits.normal[rough].T, up.T, signed=False)) > 2.0
    flat = np.isin(hits.material, [1, 3])
    assert np.abs(p[flat, 2] - 0.1).max() < 1e-9
    with pytest.raises(ValueError, match="roughness"):
        scene.bands([0.0], [0.0, 0.0], [1, 2], 4, roughness=[0.0, 0.1])
