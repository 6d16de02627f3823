"""``psvnet plan``: mask, real KITTI frame, checkpoint on a prepared folder, synthetic route (on the truth or
a checkpoint's predictions), errors."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest
import torch
from click.testing import CliRunner

from psvdata.io import read_png, write_json, write_npy, write_png
from psvdata.layout import INDEX_COLUMNS, frame_path
from psvnet.checkpoint import save_checkpoint
from psvnet.cli import main
from psvnet.methods import METHODS
from psvnet.methods.base import Method
from psvnet.planner import GroundCamera
from psvnet.planner.route import make_world, render
from psvnet.planner.world import RouteConfig

SIZE = (125, 414)
K_SMALL = np.array([[240.5, 0.0, 203.0], [0.0, 240.5, 57.6], [0.0, 0.0, 1.0]])


def synthetic_frame() -> tuple[np.ndarray, np.ndarray, GroundCamera]:
    """Mask and RGB of the synthetic route seen from its start, with the camera used."""
    camera = GroundCamera.from_height_pitch(K_SMALL, 1.65, 0.0, SIZE)
    pixels = np.stack(np.meshgrid(np.arange(SIZE[1], dtype=float), np.arange(SIZE[0], dtype=float)), -1)
    ground, on_ground = camera.backproject(pixels)
    mask, rgb = render(make_world(RouteConfig(image_size=SIZE)), np.zeros(3), ground, on_ground)
    return mask, rgb, camera


def run(args: list[str]):
    return CliRunner().invoke(main, ["plan", *args], catch_exceptions=False)


def _empty(folder):
    """An empty parameters file (the built-in defaults)."""
    (folder / "empty.yaml").write_text("")
    return folder / "empty.yaml"


def test_plan_on_a_mask_writes_json_and_png(tmp_path) -> None:
    mask, rgb, _ = synthetic_frame()
    write_png(tmp_path / "mask.png", mask * 255)
    write_png(tmp_path / "rgb.png", rgb)
    write_json(tmp_path / "calib.json", {"K": K_SMALL.tolist(), "camera_height_m": 1.65, "camera_pitch_rad": 0.0})
    out = tmp_path / "out"
    result = run(["--mask", str(tmp_path / "mask.png"), "--image", str(tmp_path / "rgb.png"), "--calib",
                  str(tmp_path / "calib.json"), "--goal", "0", "--out", str(out), "--params", str(_empty(tmp_path))])
    assert result.exit_code == 0, result.output
    record = json.loads((out / "plan.json").read_text())
    assert record["feasible"] and record["index"] is not None and record["goal"]["heading_deg"] == 0.0
    assert len(record["primitives"]["curvature"]) == 21 and record["image_size"] == list(SIZE)
    picture = read_png(out / "plan.png")
    assert picture.shape[1] == SIZE[1] and SIZE[0] < picture.shape[0] <= 2 * SIZE[0]
    assert (np.abs(picture[: SIZE[0]].astype(int) - (230, 20, 20)).sum(-1) < 60).any()  # the chosen arc in red
    assert json.loads((out / "config.json").read_text())["planner"]["n_primitives"] == 21


def test_plan_on_a_real_kitti_frame(real_data, tmp_path) -> None:
    root = real_data / "kitti_road" / "training"
    gt = read_png(root / "gt_image_2" / "um_road_000000.png")
    label = np.where((gt[..., 2] > 0) & (gt[..., 0] > 0), 1, np.where(gt.sum(-1) == 0, 255, 0)).astype(np.uint8)
    write_png(tmp_path / "label.png", label)  # prepared-label encoding 1 / 0 / 255
    for goal in ("-10", "15"):
        out = tmp_path / f"out{goal}"
        result = run(["--mask", str(tmp_path / "label.png"), "--image", str(root / "image_2" / "um_000000.png"),
                      "--calib", str(root / "calib" / "um_000000.txt"), "--goal", goal, "--out", str(out)])
        assert result.exit_code == 0, result.output
        record = json.loads((out / "plan.json").read_text())
        feasible = record["primitives"]["feasible"]
        assert record["feasible"] and feasible[record["index"]] and 0 < sum(feasible) < len(feasible)
        assert record["source"]["calib"].endswith("um_000000.txt") and (out / "plan.png").is_file()
        if goal == "-10":
            assert record["curvature"] < 0


def test_plan_reports_no_feasible_primitive_without_failing(tmp_path) -> None:
    write_png(tmp_path / "mask.png", np.zeros(SIZE, np.uint8))
    result = run(["--mask", str(tmp_path / "mask.png"), "--goal", "5,20", "--out", str(tmp_path / "out")])
    assert result.exit_code == 0 and "no feasible primitive" in result.output
    record = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert record["feasible"] is False and record["index"] is None and record["goal"]["point"] == [5.0, 20.0]


def test_plan_route_writes_gif_csv_without_collision(tmp_path) -> None:
    params = tmp_path / "params.yaml"
    params.write_text("planner:\n  n_primitives: 21\n  route:\n    image_size: [94, 310]\n    straight_m: 12.0\n"
                      "    bend_length_m: 16.0\n    bend_deg: 20.0\n    n_obstacles: 2\n    seed: 3\n")
    out = tmp_path / "route"
    result = run(["--route", "--params", str(params), "--out", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "route.json").read_text())
    assert summary["status"] == "reached" and summary["collisions"] == 0
    table = pd.read_csv(out / "route.csv")
    assert len(table) == summary["frames"] and not table["collision"].any()
    assert (out / "route.gif").stat().st_size > 0
    saved = json.loads((out / "config.json").read_text())["planner"]
    assert saved["route"]["image_size"] == [94, 310] and saved["n_primitives"] == 21


def test_plan_usage_errors(tmp_path) -> None:
    write_png(tmp_path / "mask.png", np.ones(SIZE, np.uint8))
    both = CliRunner().invoke(main, ["plan", "--mask", str(tmp_path / "mask.png"), "--route", "--out", str(tmp_path)])
    assert both.exit_code != 0 and "exactly one of" in both.output
    goal = CliRunner().invoke(main, ["plan", "--mask", str(tmp_path / "mask.png"), "--goal", "left", "--out",
                                     str(tmp_path)])
    assert goal.exit_code != 0 and "heading in degrees" in goal.output
    params = tmp_path / "params.yaml"
    params.write_text("planner:\n  n_arcs: 3\n")
    unknown = CliRunner().invoke(main, ["plan", "--mask", str(tmp_path / "mask.png"), "--params", str(params),
                                        "--out", str(tmp_path)])
    assert unknown.exit_code == 2 and "n_arcs" in unknown.output and "Traceback" not in unknown.output


@dataclass(frozen=True)
class UpwardConfig:
    """Config of the test method: a normal's y component below this is ground (camera y points down)."""

    up: float = -0.9


class UpwardNormals(Method):
    """A parameter-free method for the test: navigable where the surface normal points up."""

    name = "upward"
    Config = UpwardConfig

    @torch.no_grad()
    def predict(self, batch: dict[str, torch.Tensor], head: str | None = None) -> dict[str, torch.Tensor]:
        return {"prob": (batch["normals"][:, 1] < self.config.up).float()}


def test_plan_from_a_checkpoint_on_a_prepared_frame(tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(METHODS, "upward", f"{__name__}:UpwardNormals")
    mask, rgb, _ = synthetic_frame()
    normals = np.zeros((3, *SIZE), np.float32)
    normals[1][mask == 1] = -1.0  # the road faces up; everything else faces the camera
    normals[2][mask == 0] = -1.0
    root = tmp_path / "prepared"
    frame = "syn_000000"
    write_png(root / frame_path("test", "rgb", frame), rgb)
    write_npy(root / frame_path("test", "normals", frame), normals)
    write_json(root / frame_path("test", "calib", frame), {"K": K_SMALL.tolist(), "camera_height_m": 1.65})
    row = {c: "" for c in INDEX_COLUMNS}
    row.update(frame=frame, split="test", category="syn", sequence="0", has_label=False, height=SIZE[0],
               width=SIZE[1], fx=240.5, fy=240.5, cx=203.0, cy=57.6, rgb=frame_path("test", "rgb", frame),
               normals=frame_path("test", "normals", frame), calib=frame_path("test", "calib", frame))
    pd.DataFrame([row], columns=list(INDEX_COLUMNS)).to_csv(root / "index.csv", index=False)
    save_checkpoint(tmp_path / "upward.pt", {"method": "upward", "method_params": {}, "input_size": [63, 207],
                                             "prior": None, "state_dict": {}})
    out = tmp_path / "out"
    result = run(["--checkpoint", str(tmp_path / "upward.pt"), "--input", str(root), "--split", "test",
                  "--goal", "0", "--out", str(out)])
    assert result.exit_code == 0, result.output
    record = json.loads((out / "plan.json").read_text())
    assert record["image_size"] == [63, 207] and record["source"]["frame"] == frame
    assert record["source"]["method"] == "upward" and record["feasible"]
    # the camera of the prepared frame, scaled to the network input the mask was predicted at
    expected = GroundCamera.from_height_pitch(K_SMALL, 1.65, 0.0, SIZE).resized((63, 207))
    np.testing.assert_allclose(np.array(record["camera_P"]), expected.P)
    assert 0 < sum(record["primitives"]["feasible"]) < 21


def test_plan_route_on_a_checkpoints_predictions(tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(METHODS, "upward", f"{__name__}:UpwardNormals")
    save_checkpoint(tmp_path / "upward.pt", {"method": "upward", "method_params": {}, "input_size": [47, 155],
                                             "prior": None, "state_dict": {}})
    params = tmp_path / "params.yaml"
    params.write_text("planner:\n  route:\n    image_size: [94, 310]\n    straight_m: 12.0\n    bend_length_m: 16.0\n"
                      "    bend_deg: 20.0\n    n_obstacles: 2\n    seed: 3\n    max_steps: 4\n")
    out = tmp_path / "route"
    result = run(["--route", "--checkpoint", str(tmp_path / "upward.pt"), "--params", str(params), "--out", str(out),
                  "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "predicted masks" in result.output
    table = pd.read_csv(out / "route.csv")
    assert {"mask_source", "mask_iou", "collision"} <= set(table.columns) and len(table) == 4
    assert (table["mask_source"] == "predicted").all()
    # upward normals: all the ground, the off-road strip and the obstacles' tops included
    assert table["mask_iou"].between(0.05, 0.99).all()
    summary = json.loads((out / "route.json").read_text())
    assert summary["mask_source"] == "predicted" and summary["collisions"] == int(table["collision"].sum())
    assert summary["mean_mask_iou"] == pytest.approx(table["mask_iou"].mean(), abs=1e-4)
    assert summary["predictor"]["method"] == "upward" and summary["predictor"]["input_size"] == [47, 155]
    assert (out / "route.gif").stat().st_size > 0


def test_checkpoint_needs_input(tmp_path) -> None:
    result = CliRunner().invoke(main, ["plan", "--checkpoint", str(tmp_path / "c.pt"), "--out", str(tmp_path)])
    assert result.exit_code == 2 and "--checkpoint needs --input" in result.output
