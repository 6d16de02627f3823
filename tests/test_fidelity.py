"""``psvdata fidelity``: statistics on an analytic scene (flat road, a one-pixel kerb at a known distance
outside the GT region), the input-size resampling, and the command's outputs and errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from prepared_fixture import write_tiny_prepared

from psvdata.cli.fidelity import fidelity
from psvdata.errors import DataError
from psvdata.fidelity import SENTINEL, colour_stats, folder_stats, frame_stats, pairs_stats, resample
from psvdata.io import write_npy, write_png, write_text
from psvdata.layout import INDEX_COLUMNS, INDEX_FILE, frame_path

H, W = 60, 120
TOP, LEFT, RIGHT = 20, 40, 79  # the road: rows TOP.. (to the bottom), columns LEFT..RIGHT
SKY = 10  # rows 0..SKY-1 carry no depth (the sentinel normal)


def kerb_scene(kerb_px: int) -> tuple[np.ndarray, np.ndarray]:
    """(3, H, W) normals and (H, W) label: flat ground (0, -1, 0), a one-pixel kerb column ``kerb_px`` px
    outside each side of the road (beside the road rows only), no depth above row SKY."""
    normals = np.zeros((3, H, W), np.float32)
    normals[1] = -1.0
    normals[:, TOP:, LEFT - kerb_px] = np.array([1.0, 0.0, 0.0])[:, None]
    normals[:, TOP:, RIGHT + kerb_px] = np.array([-1.0, 0.0, 0.0])[:, None]
    normals[:, :SKY] = SENTINEL[:, None, None]
    label = np.zeros((H, W), np.uint8)
    label[TOP:, LEFT:RIGHT + 1] = 1
    return normals, label


def write_prepared(root: Path, scenes: list[tuple[np.ndarray, np.ndarray | None]], split: str = "train") -> Path:
    """A prepared folder holding only the files fidelity reads of ``scenes``: normals, labels, a grey RGB."""
    rows = []
    for k, (normals, label) in enumerate(scenes):
        frame = f"f_{k:03d}"
        paths = {m: frame_path(split, m, frame) for m in ("rgb", "depth", "normals", "label", "calib")}
        write_npy(root / paths["normals"], normals)
        write_png(root / paths["rgb"], np.full((*normals.shape[1:], 3), 128, np.uint8))
        if label is not None:
            write_png(root / paths["label"], label)
        rows.append({**{c: "" for c in INDEX_COLUMNS}, **paths, "frame": frame, "split": split,
                     "has_label": label is not None, "height": normals.shape[1], "width": normals.shape[2],
                     "label": paths["label"] if label is not None else ""})
    write_text(root / INDEX_FILE, pd.DataFrame(rows, columns=list(INDEX_COLUMNS)).to_csv(index=False))
    return root


def test_kerb_at_3_px_is_in_the_near_band_and_seen_within_5():
    stats = frame_stats(*kerb_scene(3))
    assert stats["nonflat_out_1_3"] > 0.1 and stats["nonflat_out_4_8"] == 0.0
    assert stats["kerb_within_5"] == stats["kerb_within_10"] == stats["kerb_within_20"] == 1.0
    assert stats["road_interior_nonflat"] == 0.0 and stats["kerb_chance"] == 0.0


def test_kerb_at_8_px_is_in_the_4_8_band_and_seen_within_10_not_5():
    stats = frame_stats(*kerb_scene(8))
    assert stats["nonflat_out_1_3"] == 0.0 and stats["nonflat_out_4_8"] > 0.1
    assert stats["kerb_within_5"] == 0.0
    assert stats["kerb_within_10"] == stats["kerb_within_20"] == 1.0
    assert stats["kerb_chance"] == 0.0


def test_missing_normals_are_not_non_flat():
    """The sky rows (11..20 px above the road) hold the sentinel, 90 degrees from the road normal."""
    stats = frame_stats(*kerb_scene(3))
    assert stats["nonflat_out_9_20"] == 0.0
    assert 0.0 < stats["measured_out_9_20"] < 1.0
    assert stats["measured"] == pytest.approx(1 - SKY / H)
    assert stats["measured_out_1_3"] == 1.0


def test_chance_sees_a_kerb_painted_inside_the_road():
    normals, label = kerb_scene(3)
    normals[:, :, LEFT + 10] = np.array([1.0, 0.0, 0.0])[:, None]  # inside the window 8..12 px in
    assert frame_stats(normals, label)["kerb_chance"] == pytest.approx(0.5)  # the left points only


def test_region_shape():
    stats = frame_stats(*kerb_scene(3))
    assert stats["nav_share"] == pytest.approx((H - TOP) * (RIGHT - LEFT + 1) / (H * W))
    assert stats["nav_top_row"] == pytest.approx(TOP / H)
    assert stats["nav_centroid_x"] == pytest.approx((LEFT + RIGHT) / 2 / W)


def test_label_free_ground_normal():
    stats = frame_stats(kerb_scene(3)[0], None)
    assert "kerb_within_5" not in stats
    assert stats["bottom_angle_p50_deg"] == pytest.approx(0.0, abs=1e-3)
    assert stats["bottom_nonflat"] == pytest.approx(2 / W)  # the two kerb columns


def test_input_size_averages_measured_pixels_only():
    normals = np.broadcast_to(SENTINEL[:, None, None], (3, 2, 4)).copy()
    normals[:, 0, 0] = (0.0, -1.0, 0.0)  # 2x2 cells. Left: 2 of 4 measured -> their renormalised mean
    normals[:, 1, 1] = (1.0, 0.0, 0.0)
    normals[:, 0, 2] = (0.0, -1.0, 0.0)  # right cell: 1 of 4 measured -> not measured
    label = np.zeros((2, 4), np.uint8)
    label[:, 2:] = 1
    small, small_label = resample(normals, label, (1, 2))
    assert small.shape == (3, 1, 2) and small.dtype == np.float32
    np.testing.assert_allclose(small[:, 0, 0], [2 ** -0.5, -(2 ** -0.5), 0.0], atol=1e-6)
    np.testing.assert_array_equal(small[:, 0, 1], SENTINEL)
    np.testing.assert_array_equal(small_label, [[0, 1]])


def test_folder_stats_at_two_sizes(tmp_path):
    root = write_prepared(tmp_path / "p", [kerb_scene(3), kerb_scene(8)])
    result = folder_stats(root, "train", (30, 60))
    full = result["full"]["stats"]
    assert full["kerb_within_5"] == {"mean": 0.5, "min": 0.0, "max": 1.0, "frames": 2}
    assert full["nav_mean_iou"]["mean"] == 1.0
    assert result["input"]["size"] == [30, 60] and result["input"]["stats"]["kerb_within_20"]["mean"] == 1.0


def test_cli_writes_json_and_markdown(tmp_path):
    real = write_prepared(tmp_path / "real", [kerb_scene(3)])
    unlabelled = write_tiny_prepared(tmp_path / "tiny", n_train=2, n_test=1, labelled=False)
    out = tmp_path / "out" / "fid.json"
    result = CliRunner().invoke(fidelity, ["--prepared", f"real={real}", "--prepared", f"tiny={unlabelled}@train",
                                           "--input-size", "30", "60", "--out", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["folders"]["real"]["full"]["stats"]["kerb_within_5"]["mean"] == 1.0
    tiny = data["folders"]["tiny"]
    assert tiny["frames"] == 2 and tiny["labelled_frames"] == 0 and "kerb_within_5" not in tiny["full"]["stats"]
    table = out.with_suffix(".md").read_text()
    assert table.startswith("| statistic | real (full) | tiny (full) | real (30x60) | tiny (30x60) |")
    assert "| kerb visible within 5 px | 100 % | - |" in table and table in result.output


@pytest.mark.parametrize("case", ["no_folder", "no_index", "bad_normals", "bad_split"])
def test_cli_bad_input_exits_2_naming_the_file(tmp_path, case):
    root = write_prepared(tmp_path / "p", [kerb_scene(3)])
    spec, named = f"x={root}", root / INDEX_FILE
    if case == "no_folder":
        spec, named = f"x={tmp_path / 'missing'}", tmp_path / "missing"
    elif case == "no_index":
        named.unlink()
    elif case == "bad_normals":
        named = root / frame_path("train", "normals", "f_000")
        named.write_bytes(b"not a numpy file")
    else:
        spec += "@test"
    result = CliRunner().invoke(fidelity, ["--prepared", spec, "--out", str(tmp_path / "o.json")])
    assert result.exit_code == 2 and str(named) in result.output and "Traceback" not in result.output
    assert not (tmp_path / "o.json").exists()


def test_malformed_prepared_option_is_a_usage_error(tmp_path):
    result = CliRunner().invoke(fidelity, ["--prepared", "nopath", "--out", str(tmp_path / "o.json")])
    assert result.exit_code == 2 and "NAME=PATH[@SPLIT]" in result.output


def test_no_frames_is_a_data_error(tmp_path):
    root = write_prepared(tmp_path / "p", [])
    with pytest.raises(DataError, match="frames"):
        folder_stats(root)


def trail_image(verge: tuple[int, int, int]) -> np.ndarray:
    """(H, W, 3) uint8: a brown trail on the road's columns (a shadow on part of it), ``verge`` elsewhere."""
    rgb = np.empty((H, W, 3), np.uint8)
    rgb[:] = verge
    rgb[:, LEFT:RIGHT + 1] = (128, 98, 64)
    rgb[TOP + 20:, LEFT:LEFT + 15] = (64, 49, 32)  # the same chromaticity at half the brightness
    return rgb


def test_colour_edges_are_seen_where_the_verge_differs_and_not_in_shadows():
    _, label = kerb_scene(3)
    nav = label == 1
    green = colour_stats(trail_image((77, 115, 51)), nav)
    assert green["colour_edge_within_5"] == 1.0 and green["colour_edge_chance"] == 0.0
    assert green["colour_interior_off"] == 0.0  # the shadow is no edge
    flush = colour_stats(trail_image((128, 98, 64)), nav)  # the verge coloured like the trail
    assert flush["colour_edge_within_5"] == 0.0 and flush["colour_interior_off"] == 0.0


def test_pairs_without_depth_give_colour_and_shape_statistics(tmp_path):
    _, label = kerb_scene(3)
    gt = np.where(label == 1, 255, 0).astype(np.uint8)
    gt[:5] = 128  # sky
    for name, verge in (("sample1", (77, 115, 51)), ("sample2", (128, 98, 64))):
        write_png(tmp_path / "pairs" / "image_data" / f"{name}.png", trail_image(verge))
        write_png(tmp_path / "pairs" / "gt_image" / f"{name}_fillcolor.png", gt)
    result = pairs_stats(tmp_path / "pairs", input_size=(20, 60))
    full = result["full"]["stats"]
    assert result["frames"] == 2 and full["colour_edge_within_5"]["mean"] == 0.5  # one green verge, one flush
    assert full["nav_share"]["mean"] == pytest.approx(label.mean()) and "kerb_within_5" not in full
    assert result["input"]["size"] == [20, 60] and result["input"]["stats"]["nav_mean_iou"]["frames"] == 2
    with pytest.raises(DataError, match="RGB \\+ GT pairs"):
        pairs_stats(tmp_path / "nothing")
    out = tmp_path / "fid.json"
    prepared = write_prepared(tmp_path / "prep", [kerb_scene(3)])
    run = CliRunner().invoke(fidelity, ["--prepared", f"synth={prepared}", "--pairs", f"real={tmp_path / 'pairs'}",
                                        "--out", str(out)])
    assert run.exit_code == 0, run.output
    assert set(json.loads(out.read_text())["folders"]) == {"synth", "real"} and "colour edge" in run.output
