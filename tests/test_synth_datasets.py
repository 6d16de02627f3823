"""psvdata.synth: the Cityscapes, ORFD and INDOOR trees in their real formats, checked against their
readers, ``psvdata check`` and the exact truth; the ``psvdata synth`` CLI (issue 3 item 9)."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from psvdata.errors import ConfigError
from psvdata.io import read_json, read_png, read_png_u16
from psvdata.labels import CITYSCAPES_LABELS
from psvdata.synth.cityscapes import CityscapesSynthConfig, synth_cityscapes
from psvdata.synth.indoor import IndoorSynthConfig, synth_indoor
from psvdata.synth.kitti import KittiSynthConfig
from psvdata.synth.orfd import OrfdSynthConfig, synth_orfd
from psvdata.synth.sensor import correlated_noise


def tree_digest(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under ``root``."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles in degrees between the vectors stacked on axis 0 ((3, ...) arrays); NaN for zero vectors."""
    with np.errstate(invalid="ignore", divide="ignore"):
        dot = np.sum(a * b, axis=0) / (np.linalg.norm(a, axis=0) * np.linalg.norm(b, axis=0))
    return np.degrees(np.arccos(np.clip(dot, -1.0, 1.0)))


# --- Cityscapes ----------------------------------------------------------------------------------
def test_cityscapes_tree(tmp_path) -> None:
    cfg = CityscapesSynthConfig(frames=2, val_frames=1, width=256, height=128, seed=1)
    synth_cityscapes(cfg, tmp_path / "raw", tmp_path / "truth", progress=False)
    raw = tmp_path / "raw"
    stem = "train/aachen/aachen_000000_000019"
    image = read_png(raw / f"leftImg8bit/{stem}_leftImg8bit.png")
    disp = read_png_u16(raw / f"disparity/{stem}_disparity.png")
    ids = read_png(raw / f"gtFine/{stem}_gtFine_labelIds.png", mode="unchanged")
    cam = read_json(raw / f"camera/{stem}_camera.json")
    assert image.shape == (128, 256, 3) and disp.shape == ids.shape == (128, 256) and ids.dtype == np.uint8
    assert set(cam) == {"extrinsic", "intrinsic"}
    assert set(cam["extrinsic"]) == {"baseline", "pitch", "roll", "yaw", "x", "y", "z"}
    assert set(cam["intrinsic"]) == {"fx", "fy", "u0", "v0"}
    assert set(np.unique(ids)) <= {lab.id for lab in CITYSCAPES_LABELS} and {7, 23} <= set(np.unique(ids))
    assert (raw / "leftImg8bit/val/frankfurt/frankfurt_000000_000019_leftImg8bit.png").is_file()
    # Disparity decodes to the exact depth within the disparity noise; 0 and holes are invalid.
    depth = np.load(tmp_path / f"truth/{stem}_depth.npy")
    ok = disp > 1
    assert 0.5 < ok.mean() < 0.97 and np.all(disp[depth == 0] == 0)
    d = (disp[ok].astype(float) - 1) / 256
    z = cam["extrinsic"]["baseline"] * cam["intrinsic"]["fx"] / d
    d_exact = cam["extrinsic"]["baseline"] * cam["intrinsic"]["fx"] / depth[ok]
    assert np.std(d - d_exact) == pytest.approx(cfg.disparity_sigma_px, rel=0.25)
    assert np.median(np.abs(z - depth[ok]) / depth[ok]) < 0.1
    # Road ids sit on the ground: exact normals close to the camera's up direction (pitch ~ 0.04 rad).
    normals = np.load(tmp_path / f"truth/{stem}_normals.npy")
    pitch = cam["extrinsic"]["pitch"]
    up = np.array([0.0, -np.cos(pitch), -np.sin(pitch)])
    assert np.median(angle_deg(normals[:, ids == 7], up[:, None])) < 3.0
    check = pytest.importorskip("psvdata.check")
    report = check.check_raw("cityscapes", raw, progress=False)
    assert report.ok, report.format()


@pytest.mark.parametrize("corr_px", [0.0, 2.0, 4.0])
def test_cityscapes_disparity_noise_is_correlated_like_sgm(corr_px) -> None:
    # Unit std at every correlation length; the lag-1 autocorrelation of white noise blurred by a
    # Gaussian of std s is exp(-1 / (4 s^2)) (0 for independent pixels).
    noise = correlated_noise(np.random.default_rng(0), (256, 512), corr_px)
    assert noise.std() == pytest.approx(1.0, abs=0.01)
    lag1 = np.corrcoef(noise[:, :-1].ravel(), noise[:, 1:].ravel())[0, 1]
    expected = np.exp(-1.0 / (4.0 * corr_px ** 2)) if corr_px else 0.0
    assert lag1 == pytest.approx(expected, abs=0.03)


# --- ORFD ----------------------------------------------------------------------------------------
def test_orfd_tree(tmp_path, real_data) -> None:
    cfg = OrfdSynthConfig(frames=2, val_frames=1, test_frames=1, frames_per_sequence=2, width=192, height=108,
                          seed=2)
    synth_orfd(cfg, tmp_path / "raw", tmp_path / "truth", progress=False)
    raw = tmp_path / "raw"
    images = sorted(raw.glob("*/*/image_data/*.png"))
    assert len(images) == 4
    assert {p.parts[-4] for p in images} == {"training", "validation", "testing"}
    img = images[0]
    ts = img.stem
    assert re.fullmatch(r"\d{13}", ts) and re.fullmatch(r"y\d{4}_\d{4}", img.parts[-3])
    seq = img.parent.parent
    gt = read_png(seq / f"gt_image/{ts}_fillcolor.png", mode="unchanged")
    assert gt.dtype == np.uint8 and gt.ndim == 2 and set(np.unique(gt)) <= {0, 128, 255}
    assert {128, 255} <= set(np.unique(gt))
    calib_text = (seq / f"calib/{ts}.txt").read_text()
    real_text = next((real_data / "orfd/testing/y0613_1242/calib").glob("*.txt")).read_text()
    assert [ln.split(":")[0] for ln in calib_text.split("\n")] == [ln.split(":")[0] for ln in real_text.split("\n")]
    assert calib_text.endswith(" ") == real_text.endswith(" ")
    from psvdata.readers.orfd import read_orfd_calib

    calib = read_orfd_calib(seq / f"calib/{ts}.txt")
    lidar = np.fromfile(seq / f"lidar_data/{ts}.bin", dtype="<f4").reshape(-1, 5)
    assert lidar.shape[0] > 10000 and set(np.unique(lidar[:, 4])) <= set(range(cfg.lidar_beams))
    # LiDAR -> vehicle -> camera with the written calib lands on the exact depth.
    dense = read_png_u16(seq / f"dense_depth/{ts}.png").astype(float) / 256
    sparse = read_png_u16(seq / f"sparse_depth/{ts}.png").astype(float) / 256
    pv = lidar[:, :3].astype(float) @ calib.lidar_R.T + calib.lidar_T
    pc = pv @ calib.cam_RT[:3, :3].T + calib.cam_RT[:3, 3]
    pc = pc[pc[:, 2] > 0.5]
    uvw = pc @ calib.cam_K.T
    u, v = np.round(uvw[:, 0] / uvw[:, 2]).astype(int), np.round(uvw[:, 1] / uvw[:, 2]).astype(int)
    inside = (u >= 0) & (u < cfg.width) & (v >= 0) & (v < cfg.height)
    assert inside.sum() > 1000
    hit = sparse > 0
    rel = np.abs(sparse[hit] - dense[hit]) / np.maximum(dense[hit], 1e-3)
    assert np.median(rel) < 0.05
    # Traversable pixels lie on the gentle track surface.
    normals = np.load(tmp_path / f"truth/{seq.relative_to(raw)}/{ts}_normals.npy")
    label = read_png(tmp_path / f"truth/{seq.relative_to(raw)}/{ts}_label.png", mode="gray")
    np.testing.assert_array_equal(label == 1, gt == 255)
    R = calib.cam_RT[:3, :3]
    up_cam = R @ np.array([0.0, 0.0, 1.0])  # vehicle z up in camera axes (vehicle roughly level)
    assert np.median(angle_deg(normals[:, gt == 255], up_cam[:, None])) < 12.0
    check = pytest.importorskip("psvdata.check")
    report = check.check_raw("orfd", raw, progress=False)
    assert report.ok, report.format()


# --- INDOOR --------------------------------------------------------------------------------------
def test_indoor_tree_and_sne(tmp_path) -> None:
    cfg = IndoorSynthConfig(frames=2, frames_per_sequence=2, width=160, height=120, fx=130.0, seed=4)
    synth_indoor(cfg, tmp_path / "raw", tmp_path / "truth", progress=False)
    seq = tmp_path / "raw/room_000"
    cam = read_json(seq / "camera.json")
    assert {"fx", "fy", "cx", "cy", "depth_scale"} <= set(cam) and cam["depth_scale"] == 1000.0
    depth = read_png_u16(seq / "depth/000001.png").astype(float) / cam["depth_scale"]
    assert read_png(seq / "rgb/000001.png").shape == (120, 160, 3)
    exact = np.load(tmp_path / "truth/room_000/000001_depth.npy")
    ok = depth > 0
    assert 0.8 < ok.mean() < 1.0
    err = depth[ok] - exact[ok]
    assert np.all(np.abs(err) < 5 * cfg.depth_noise_k * exact[ok] ** 2 + 0.001)
    # The error is spatially correlated like a structured-light sensor's (4 px: lag-1 correlation ~0.98 of
    # the noise field; depth quantisation to 1 mm lowers it a little), not independent per pixel.
    scaled = np.where(ok, (depth - exact) / (cfg.depth_noise_k * np.maximum(exact, 0.3) ** 2), np.nan)
    pairs = np.stack([scaled[:, :-1].ravel(), scaled[:, 1:].ravel()])
    pairs = pairs[:, np.isfinite(pairs).all(0)]
    assert np.corrcoef(pairs)[0, 1] > 0.8
    normals_mod = pytest.importorskip("psvdata.geometry.normals")
    K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]])
    sne = np.asarray(normals_mod.sne_normals(exact, K))
    exact_n = np.load(tmp_path / "truth/room_000/000001_normals.npy")
    valid = ~np.all(sne == np.array([0, 0, -1.0])[:, None, None], axis=0) & (exact > 0)
    assert np.median(np.minimum(angle_deg(sne[:, valid], exact_n[:, valid]),
                                180 - angle_deg(sne[:, valid], exact_n[:, valid]))) < 1.0
    check = pytest.importorskip("psvdata.check")
    report = check.check_raw("indoor", tmp_path / "raw", progress=False)
    assert report.ok, report.format()


# --- CLI -----------------------------------------------------------------------------------------
def test_cli_synth_params_and_flags(tmp_path) -> None:
    from psvdata.cli import main

    params = tmp_path / "params.yaml"
    params.write_text("synth:\n  indoor:\n    frames: 1\n    width: 64\n    height: 48\n    fx: 50.0\n")
    runner = CliRunner()
    result = runner.invoke(main, ["synth", "indoor", "--out", str(tmp_path / "raw"), "--params", str(params),
                                  "--seed", "5", "--quiet"])
    assert result.exit_code == 0, result.output
    assert "synth indoor: 1 frames" in result.output
    assert read_png(tmp_path / "raw/room_000/rgb/000000.png").shape == (48, 64, 3)
    saved = read_json(tmp_path / "raw/.synth_config.json")
    assert saved["config"]["seed"] == 5 and saved["config"]["fx"] == 50.0
    check = pytest.importorskip("psvdata.check")
    report = check.check_raw("indoor", tmp_path / "raw", progress=False)  # the saved config does not disturb it
    assert report.ok, report.format()
    params.write_text("synth:\n  indoor:\n    frams: 1\n")
    bad = runner.invoke(main, ["synth", "indoor", "--out", str(tmp_path / "x"), "--params", str(params)])
    assert bad.exit_code != 0 and "frams" in bad.output
    missing = runner.invoke(main, ["synth", "kitti"])
    assert missing.exit_code != 0 and "--out" in missing.output
    with pytest.raises(ConfigError, match="categories"):
        KittiSynthConfig(categories=("xx",))


@pytest.mark.parametrize("name", ["cityscapes", "orfd", "indoor"])
def test_same_seed_same_bytes_any_jobs(tmp_path, name) -> None:
    from psvdata.synth import generator

    cls, run = generator(name)
    small = {"cityscapes": dict(frames=2, val_frames=0, width=96, height=48),
             "orfd": dict(frames=2, val_frames=0, test_frames=0, frames_per_sequence=2, width=64, height=36),
             "indoor": dict(frames=2, frames_per_sequence=1, width=64, height=48, fx=52.0)}[name]
    run(cls(seed=11, jobs=1, **small), tmp_path / "a", tmp_path / "ta", progress=False)
    run(cls(seed=11, jobs=2, **small), tmp_path / "b", tmp_path / "tb", progress=False)
    run(cls(seed=12, jobs=1, **small), tmp_path / "c", None, progress=False)
    a, b, c = (tree_digest(tmp_path / k) for k in "abc")
    assert a == b and tree_digest(tmp_path / "ta") == tree_digest(tmp_path / "tb")
    if name != "orfd":  # ORFD draws its sequence names and timestamps from the seed
        assert a.keys() == c.keys()
    assert set(a.values()).isdisjoint(c.values())  # a different seed changes every file

