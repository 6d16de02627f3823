"""Pictures of a planning step like the paper's: primitives in green, the optimal one in red, a goal
arrow, and an SEDF panel (drawn with OpenCV into RGB arrays)."""

from __future__ import annotations

import cv2
import numpy as np

from psvnet.planner.plan import Goal, Planner, PlanResult

GREEN = (40, 200, 40)
DARK_GREEN = (20, 90, 20)
RED = (230, 20, 20)
GOAL = (255, 200, 0)
WHITE = (255, 255, 255)


def mask_rgb(mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 rendering of a navigable mask: navigable light purple, the rest dark grey."""
    out = np.full((*mask.shape, 3), 50, np.uint8)
    out[np.asarray(mask) > 0] = (190, 160, 230)
    return out


def sedf_rgb(field: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 viridis rendering of an SEDF in [0, 1]; NaN (outside the planning area) grey."""
    field = np.asarray(field)
    gray = np.clip(np.nan_to_num(field, nan=0.0) * 255.0, 0, 255).astype(np.uint8)
    out = cv2.cvtColor(cv2.applyColorMap(gray, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
    out[np.isnan(field)] = (90, 90, 90)
    return out


def draw_overlay(image: np.ndarray, planner: Planner, result: PlanResult, goal: Goal | None,
                 label_top: int = 0) -> np.ndarray:
    """Draw the primitives (feasible green, infeasible dark green, chosen red), the goal arrow and a label.

    Args:
        image: (H, W, 3) uint8 at the planner's resolution (copied, not modified).
        label_top: image row of the label's top edge.
    """
    out = np.ascontiguousarray(image.copy())
    h, w = out.shape[:2]
    thick = max(1, round(w / 600))
    scale = 8  # sub-pixel drawing precision (cv2 shift bits = 3)
    if goal is not None:  # under the arcs, wider than them, so a chosen arc along it stays visible
        _goal_arrow(out, planner, goal, 4 * thick)
    for i in np.argsort(result.feasible_mask, kind="stable"):
        if result.index is not None and i == result.index:
            continue
        _polyline(out, planner, i, GREEN if result.feasible_mask[i] else DARK_GREEN, thick, scale)
    if result.index is not None:
        _polyline(out, planner, result.index, RED, 2 * thick, scale)
    label = (f"k = {result.chosen_curvature:+.3f} 1/m  cost {result.cost[result.index]:.3f}"
             if result.index is not None else "no feasible primitive")
    (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4 * thick, thick)
    cv2.rectangle(out, (2, label_top + 2), (10 + tw, label_top + 10 + th + base), (0, 0, 0), -1)
    cv2.putText(out, label, (6, label_top + 6 + th), cv2.FONT_HERSHEY_SIMPLEX, 0.4 * thick, WHITE, thick,
                cv2.LINE_AA)
    return out


def plan_figure(image: np.ndarray | None, mask: np.ndarray, planner: Planner, result: PlanResult,
                goal: Goal | None, field: np.ndarray | None = None) -> np.ndarray:
    """(H + h, W, 3) uint8: the image (or the rendered mask) with the overlay, above the SEDF with the overlay
    (its rows cropped to the planning area, h <= H).

    Args:
        image: (H, W, 3) uint8 RGB at the mask's size, or None to show the mask.
        mask: (H, W) navigable mask.
        field: the SEDF (computed from ``mask`` when None).
    """
    base = mask_rgb(mask) if image is None else image
    if base.shape[:2] != mask.shape:
        raise ValueError(f"plan_figure: image {base.shape[:2]} and mask {mask.shape} differ in size")
    field = planner.sedf(mask) if field is None else field
    rows = np.flatnonzero(np.isfinite(field).any(axis=1))
    top = max(0, int(rows.min()) - 8) if rows.size else 0
    panel = draw_overlay(sedf_rgb(field), planner, result, None, label_top=top)
    return np.vstack([draw_overlay(base, planner, result, goal), panel[top:]])


def _polyline(out: np.ndarray, planner: Planner, i: int, colour: tuple[int, int, int], thick: int, scale: int) -> None:
    pts = planner.uv[i][planner.evaluated[i]]
    if len(pts) >= 2:
        cv2.polylines(out, [np.rint(pts * scale).astype(np.int32)], False, colour, thick, cv2.LINE_AA, shift=3)


def _goal_arrow(out: np.ndarray, planner: Planner, goal: Goal, thick: int) -> None:
    length = planner.primitives.length
    middle = len(planner.primitives.curvature) // 2
    seen = planner.evaluated[middle]
    start_z = float(planner.primitives.points[middle][seen][0, 1]) if seen.any() else length / 3
    if goal.point is not None:
        end = np.asarray(goal.point, np.float64)
    else:
        g = np.radians(goal.heading_deg)
        end = np.array([np.sin(g), np.cos(g)]) * length
    start = np.array([0.0, start_z])
    if end[1] <= start_z:  # behind the visible ground: point the arrow sideways at the start's depth
        end = start + np.array([np.sign(end[0]) * length / 3, 0.0])
    (a, b), front = planner.camera.project(np.stack([start, end]))
    if not front.all():
        return
    h, w = out.shape[:2]
    ok, p, q = cv2.clipLine((0, 0, w, h), tuple(int(v) for v in np.rint(a)), tuple(int(v) for v in np.rint(b)))
    if ok and p != q:
        cv2.arrowedLine(out, p, q, GOAL, thick, cv2.LINE_AA, tipLength=0.15)
