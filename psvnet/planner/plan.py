"""Choose a motion primitive over a navigable mask: SEDF collision cost + target cost, infeasible arcs out.

Per arc i over its evaluated samples E_i (see below)::

    C_collision[i] = mean_{p in E_i} (1 - sedf(p))                       in [0, 1]
    C_target[i]    = (1 - end_i . d / L) / 2                    heading goal d = (sin g, cos g)
                   = |goal - end_i| / (|goal| + L)              ground-point goal
    cost[i]        = w1 C_collision[i] + w2 C_target[i]

Both target costs lie in [0, 1]: progress along the goal direction, or the remaining distance to the
goal point, of the arc's end point ``end_i`` (L = arc length).

Feasibility decisions: the ground just ahead of the vehicle projects below the image (KITTI: the
first ~6 m; the bottom ``bottom_margin`` of the image rows counts as below it too), so each arc's
samples before it first enters the image are checked against the memory of earlier frames where it
knows the ground (``memory``, see :meth:`Planner.carry`) and are otherwise not evaluated. From the first
sample inside the image on, every sample must stay inside the image (an arc leaving through the sides
or the top enters unobserved space: infeasible), lie on a navigable pixel, and have at least
``min_clearance_m`` of ground clearance (``psvnet.planner.sedf``; set it to half the vehicle width plus
a margin). An arc that never enters the image is infeasible. Ties in cost go to the smaller
|curvature|. When no arc is feasible the result says so (``feasible = False``); nothing is raised.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from psvnet.planner.camera import GroundCamera
from psvnet.planner.config import PlannerConfig
from psvnet.planner.primitives import Primitives, make_primitives
from psvnet.planner.sedf import UNKNOWN, BevGrid, GroundSedf, scale


@dataclass(frozen=True)
class Goal:
    """Where to go: a heading (degrees from straight ahead, positive right) or a ground point (x, z) in metres
    in the vehicle frame. Exactly one is set."""

    heading_deg: float | None = None
    point: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if (self.heading_deg is None) == (self.point is None):
            raise ValueError("Goal: give exactly one of heading_deg or point")
        if self.point is not None and float(np.hypot(*self.point)) == 0.0:
            raise ValueError("Goal: the goal point must not be the vehicle position (0, 0)")

    @classmethod
    def parse(cls, text: str) -> Goal:
        """``"15"`` -> heading 15 degrees; ``"3.5,20"`` -> ground point x = 3.5 m, z = 20 m."""
        parts = [p.strip() for p in str(text).split(",")]
        try:
            values = [float(p) for p in parts]
        except ValueError as exc:
            raise ValueError(f"goal {text!r}: expected a heading in degrees ('15') or a ground point 'x,z' "
                             "in metres ('3.5,20')") from exc
        if len(values) == 1:
            return cls(heading_deg=values[0])
        if len(values) == 2:
            return cls(point=(values[0], values[1]))
        raise ValueError(f"goal {text!r}: expected 1 (heading) or 2 (x,z) numbers, found {len(values)}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready goal."""
        return {"heading_deg": self.heading_deg, "point": None if self.point is None else list(self.point)}


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one planning step.

    Attributes:
        feasible: some arc is feasible.
        index: chosen arc (None when infeasible).
        reason: empty, or why nothing is feasible (``"no feasible primitive: ..."``).
        cost, collision_cost, target_cost: (N,) float64 (cost ``inf`` for infeasible arcs).
        feasible_mask: (N,) bool.
        curvature: (N,) 1/m.
        counts: arcs per outcome (feasible, leaves_image, crosses_non_navigable, below_min_clearance).
        bev: (rows, cols) uint8 BEV of the planning area as seen by the image and the memory (1 / 0 / ``UNKNOWN``),
            for :meth:`Planner.carry`.
    """

    feasible: bool
    index: int | None
    reason: str
    cost: np.ndarray
    collision_cost: np.ndarray
    target_cost: np.ndarray
    feasible_mask: np.ndarray
    curvature: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)
    bev: np.ndarray | None = None

    @property
    def chosen_curvature(self) -> float | None:
        return None if self.index is None else float(self.curvature[self.index])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (per-arc arrays as lists; infinite costs as null)."""
        def finite(a: np.ndarray) -> list[float | None]:
            return [float(v) if np.isfinite(v) else None for v in a]
        out: dict[str, Any] = {"feasible": self.feasible, "index": self.index, "reason": self.reason,
                               "curvature": self.chosen_curvature, "counts": dict(self.counts)}
        if self.index is not None:
            out.update(cost=float(self.cost[self.index]), collision_cost=float(self.collision_cost[self.index]),
                       target_cost=float(self.target_cost[self.index]))
        out["primitives"] = {"curvature": [float(k) for k in self.curvature], "cost": finite(self.cost),
                             "collision_cost": finite(self.collision_cost), "target_cost": finite(self.target_cost),
                             "feasible": [bool(f) for f in self.feasible_mask]}
        return out


class Planner:
    """The primitive library projected once for a fixed camera; :meth:`plan` runs per frame.

    Args:
        config: planner parameters.
        camera: the camera at the resolution of the masks to plan on.
    """

    def __init__(self, config: PlannerConfig, camera: GroundCamera) -> None:
        self.config = config
        self.camera = camera
        self.primitives: Primitives = make_primitives(config.n_primitives, config.max_curvature,
                                                      config.arc_length_m, config.n_samples)
        h, w = camera.height, camera.width
        uv, in_front = camera.project(self.primitives.points)  # (N, S, 2)
        self.uv = uv
        col = np.rint(uv[..., 0])
        row = np.rint(uv[..., 1])
        seen_rows = h - round(config.bottom_margin * h)
        inside = in_front & (col >= 0) & (col < w) & (row >= 0) & (row < seen_rows)
        below = in_front & (row >= seen_rows) & ~inside
        entered = np.cumsum(inside, axis=1) > 0
        # evaluated samples: from the first one inside the image on; before it, only the blind zone below
        self.evaluated = entered
        self.enters = inside.any(axis=1)
        self.stays = np.all(inside | (~entered & below), axis=1)
        rows = np.clip(row, 0, h - 1).astype(np.intp)
        cols = np.clip(col, 0, w - 1).astype(np.intp)
        self.flat_index = rows * w + cols  # (N, S)
        grid = BevGrid.covering(self.primitives.points, config.clearance_radius_m + config.bev_resolution_m,
                                config.bev_resolution_m)
        self.ground = GroundSedf(camera, grid, h - seen_rows)
        cell_row, cell_col, _ = grid.cell(self.primitives.points)
        self.flat_cell = cell_row * grid.cols + cell_col  # (N, S)

    def sedf(self, mask: np.ndarray, memory: np.ndarray | None = None) -> np.ndarray:
        """(H, W) float32 SEDF of a mask at this planner's resolution (NaN outside the planning area; figures)."""
        return self.ground.image_sedf(self._check(mask), self.config.clearance_radius_m, memory)

    def carry(self, result: PlanResult, curvature: float, distance_m: float) -> np.ndarray:
        """The memory for the next frame: ``result``'s BEV moved by driving ``distance_m`` along ``curvature``."""
        if result.bev is None:
            raise ValueError("Planner.carry: the result holds no BEV")
        return self.ground.carry(result.bev, curvature, distance_m)

    def target_cost(self, goal: Goal) -> np.ndarray:
        """(N,) target cost of every arc for ``goal`` (module docstring)."""
        end = self.primitives.points[:, -1]
        length = self.primitives.length
        if goal.heading_deg is not None:
            g = np.radians(goal.heading_deg)
            return (1.0 - (end[:, 0] * np.sin(g) + end[:, 1] * np.cos(g)) / length) / 2.0
        point = np.asarray(goal.point, np.float64)
        return np.linalg.norm(point[None] - end, axis=1) / (np.linalg.norm(point) + length)

    def plan(self, mask: np.ndarray, goal: Goal, memory: np.ndarray | None = None) -> PlanResult:
        """Choose an arc.

        Args:
            mask: (H, W) bool / {0, 1} navigable mask at the camera's resolution.
            goal: where to go (vehicle frame).
            memory: optional BEV of earlier frames (:meth:`carry`) for the ground the image does not see.
        """
        mask = self._check(mask)
        cfg = self.config
        bev = self.ground.bev_mask(mask, memory)
        dist_m = self.ground.distance_m(bev).reshape(-1)[self.flat_cell]
        clearance = scale(dist_m, cfg.clearance_radius_m)
        navigable = np.where(self.evaluated, mask.reshape(-1)[self.flat_index] > 0, bev.reshape(-1)[self.flat_cell] > 0)
        ev = self.evaluated
        if memory is not None:
            ev = ev | (memory.reshape(-1)[self.flat_cell] != UNKNOWN)
        crosses = np.any(ev & ~navigable, axis=1)
        tight = np.any(ev & navigable & (dist_m < cfg.min_clearance_m), axis=1) & ~crosses
        outside = ~(self.enters & self.stays)
        feasible = ~outside & ~crosses & ~tight
        collision = np.where(ev, 1.0 - clearance, 0.0).sum(axis=1) / np.maximum(ev.sum(axis=1), 1)
        target = self.target_cost(goal)
        cost = np.where(feasible, cfg.w_collision * collision + cfg.w_target * target, np.inf)
        counts = {"feasible": int(feasible.sum()), "leaves_image": int(outside.sum()),
                  "crosses_non_navigable": int((crosses & ~outside).sum()),
                  "below_min_clearance": int((tight & ~outside).sum())}
        if not feasible.any():
            reason = (f"no feasible primitive: of {feasible.size} arcs {counts['leaves_image']} leave the image, "
                      f"{counts['crosses_non_navigable']} cross non-navigable pixels, "
                      f"{counts['below_min_clearance']} pass closer than {cfg.min_clearance_m} m")
            return PlanResult(False, None, reason, cost, collision, target, feasible, self.primitives.curvature,
                              counts, self.ground.known(bev, memory))
        order = np.lexsort((np.abs(self.primitives.curvature), cost))
        return PlanResult(True, int(order[0]), "", cost, collision, target, feasible, self.primitives.curvature,
                          counts, self.ground.known(bev, memory))

    def _check(self, mask: np.ndarray) -> np.ndarray:
        mask = np.asarray(mask)
        expected = (self.camera.height, self.camera.width)
        if mask.shape != expected:
            raise ValueError(f"planner: mask of shape {expected} expected (the camera's resolution), "
                             f"got {mask.shape}; resize the camera with GroundCamera.resized")
        return mask


def make_planner(config: PlannerConfig, size: tuple[int, int], calib: dict[str, Any] | None = None,
                 calib_size: tuple[int, int] | None = None, source: str = "calib") -> Planner:
    """A planner for masks of ``size`` = (H, W).

    Args:
        config: planner parameters (its default camera is used when ``calib`` is None).
        size: mask (H, W).
        calib: prepared calib dict (``psvdata.layout``) or parsed KITTI calib, for an image of ``calib_size``.
        calib_size: (H, W) the calibration refers to (default ``size``).
    """
    if calib is None:
        camera = GroundCamera.from_height_pitch(config.default_K(), config.camera_height_m, config.camera_pitch_rad,
                                                config.image_size)
    else:
        camera = GroundCamera.from_calib(calib, calib_size or size, default_height_m=config.camera_height_m,
                                         default_pitch_rad=config.camera_pitch_rad, source=source)
    if (camera.height, camera.width) != tuple(size):
        camera = camera.resized(size)
    return Planner(config, camera)
