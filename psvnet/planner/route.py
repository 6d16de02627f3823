"""Receding-horizon planning over a synthetic image sequence (predict, plan, pick).

Decision (how the sequence is produced): a small top-down world, rasterised at ``resolution_m`` per
cell: a road corridor (``road_width_m`` wide) along a centreline that runs straight, bends by
``bend_deg`` over ``bend_length_m`` and runs straight again, with round obstacles of seeded radius and
height (vertical cylinders) placed alternately left and right of the centreline. Each frame
(:mod:`psvnet.planner.scene`), the planner's camera is ray cast into the world: exact Z-depth, a shaded
RGB picture and the truth mask (navigable where the nearest hit is obstacle-free road). The mask planned
on is that truth, or (predict step) a predictor's output from the RGB and the SNE normals of the depth;
its IoU against the truth is recorded. The planner chooses an
arc for a goal point ``lookahead_m`` ahead along the centreline (the mission's carrot), the vehicle
drives the first ``step_m`` of it, the planner's ground memory is moved by that motion (so the blind
zone below the image is checked against what earlier frames saw), and the loop repeats until the
vehicle is within ``goal_radius_m`` of the route's end, no arc is feasible (status ``stopped``), or
``max_steps`` frames.

Collision: any of the vehicle footprint's sample points (a ``vehicle_width_m`` x ``vehicle_length_m``
rectangle whose front edge is ``front_overhang_m`` ahead of the camera), checked every
``check_every_m`` along each executed step, on a non-navigable world cell. Collisions are counted, never
raised (a predicted mask may be wrong).

:func:`render` is the flat-ground view (every pixel back-projected onto the ground plane and looked up,
obstacles as footprints, no occlusion) used to time the planner (:mod:`psvnet.planner.bench`).

Length (over ~350 lines): the world, the per-step loop and its record are one unit; the worlds with
scenery live in :mod:`psvnet.planner.worlds`, the drive over seeds in :mod:`psvnet.planner.run`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from psvdata.geometry import sne_normals
from psvnet.planner.plan import Goal, Planner, PlanResult
from psvnet.planner.primitives import advance, to_vehicle, to_world
from psvnet.planner.scene import Rays, View, plain_scene, render_view
from psvnet.planner.world import RouteConfig, World, centreline, route_length

Predictor = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``predictor(rgb (H, W, 3) uint8, normals (3, H, W) float32 unit camera-frame) -> (H, W) bool navigable``."""

CSV_COLUMNS = ("frame", "x_m", "z_m", "heading_deg", "goal_x_m", "goal_z_m", "feasible", "index", "curvature",
               "cost", "collision_cost", "target_cost", "n_feasible", "clearance_m", "collision",
               "mask_source", "mask_iou", "plan_ms", "predict_ms")


def make_world(config: RouteConfig, margin_m: float = 20.0) -> World:
    """The world of ``config.world``: the plain world rasterised here (module docstring; the road runs
    ``margin_m`` beyond the goal and behind the start), the others built by :mod:`psvnet.planner.worlds`."""
    if config.world != "plain":
        from psvnet.planner.worlds import make_scene_world

        return make_scene_world(config)
    res = config.resolution_m
    s_line, line = centreline(config, extra_m=margin_m, back_m=config.vehicle_length_m + 5.0)
    lo = line.min(0) - margin_m
    hi = line.max(0) + margin_m
    shape = (int(np.ceil((hi[1] - lo[1]) / res)) + 1, int(np.ceil((hi[0] - lo[0]) / res)) + 1)
    road = np.zeros(shape, np.uint8)
    pix = np.rint((line - lo) / res * 8).astype(np.int32)  # 3 bits of sub-cell precision
    cv2.polylines(road, [pix], False, 1, max(1, round(config.road_width_m / res)), cv2.LINE_8, shift=3)
    rng = np.random.default_rng(config.seed)
    goal_s = route_length(config)
    along = np.linspace(0.35, 0.9, config.n_obstacles) * goal_s if config.n_obstacles else np.zeros(0)
    obstacles = []
    navigable = road.copy()
    for i, s in enumerate(along):
        j = min(int(np.searchsorted(s_line, s)), len(line) - 2)
        tangent = line[j + 1] - line[j]
        tangent /= np.linalg.norm(tangent)
        right = np.array([tangent[1], -tangent[0]])
        side = -1.0 if i % 2 == 0 else 1.0  # first obstacle on the left
        offset = side * rng.uniform(*config.obstacle_offset_m)
        radius = rng.uniform(*config.obstacle_radius_m)
        centre = line[j] + offset * right
        obstacles.append((centre[0], centre[1], radius))
        cv2.circle(navigable, tuple(int(v) for v in np.rint((centre - lo) / res * 8)), int(round(radius / res * 8)),
                   0, -1, cv2.LINE_8, shift=3)
    heights = rng.uniform(*config.obstacle_height_m, size=config.n_obstacles)  # after placement: same positions
    clearance = cv2.distanceTransform(navigable, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * np.float32(res)
    route = (s_line >= -res / 2) & (s_line <= goal_s + res / 2)
    world = World(navigable, clearance, road.astype(bool), line[route], (float(lo[0]), float(lo[1])), res,
                  np.array(obstacles, np.float64).reshape(-1, 3), heights)
    return dataclasses.replace(world, scene=plain_scene(world))


def render(world: World, pose: np.ndarray, ground_xz: np.ndarray, on_ground: np.ndarray,
           ) -> tuple[np.ndarray, np.ndarray]:
    """Render the flat-ground view of one frame (module docstring).

    Args:
        pose: (3,) world (x, z, heading).
        ground_xz: (H, W, 2) vehicle-frame ground point of every pixel (``GroundCamera.backproject``).
        on_ground: (H, W) bool, the pixel sees the ground.

    Returns:
        mask: (H, W) uint8 1 navigable / 0 not; rgb: (H, W, 3) uint8.
    """
    value = np.where(on_ground, world.lookup(to_world(pose, ground_xz)), -1)
    mask = (value == 1).astype(np.uint8)
    rgb = np.empty((*mask.shape, 3), np.uint8)
    rgb[:] = (70, 140, 60)  # grass: ground off the road
    rgb[value == 1] = (128, 128, 128)
    rgb[(value == 0) & on_ground] = (180, 40, 30)  # obstacles
    rgb[~on_ground] = (150, 190, 235)  # sky
    return mask, rgb


def footprint(config: RouteConfig) -> np.ndarray:
    """(P, 2) vehicle-frame sample points of the footprint rectangle (edges included, <= 0.25 m apart)."""
    nx = max(2, int(np.ceil(config.vehicle_width_m / 0.25)) + 1)
    nz = max(2, int(np.ceil(config.vehicle_length_m / 0.25)) + 1)
    x = np.linspace(-config.vehicle_width_m / 2, config.vehicle_width_m / 2, nx)
    z = np.linspace(config.front_overhang_m - config.vehicle_length_m, config.front_overhang_m, nz)
    return np.stack(np.meshgrid(x, z), -1).reshape(-1, 2)


def sweep(world: World, pose: np.ndarray, curvature: float, distance_m: float, body: np.ndarray,
          every_m: float) -> tuple[bool, float]:
    """Check the footprint ``body`` (P, 2) along a drive of ``distance_m`` on an arc from ``pose``, every
    ``every_m`` metres (both ends included).

    Returns:
        (collision: some footprint point is on a non-navigable cell, smallest footprint clearance in metres).
    """
    steps = np.linspace(0.0, distance_m, max(2, int(np.ceil(distance_m / every_m)) + 1))
    points = np.stack([to_world(advance(pose, curvature, d), body) for d in steps])
    return bool((world.lookup(points) != 1).any()), float(world.clearance(points).min())


@dataclass(frozen=True)
class RouteResult:
    """Outcome of a receding-horizon run.

    Attributes:
        status: ``reached``, ``stopped`` (no feasible arc) or ``max_steps``.
        rows: per-frame records (keys ``CSV_COLUMNS``).
        collisions: number of executed steps whose footprint touched non-navigable ground (one obstacle driven
            over touches it on consecutive steps; ``summary()["collision_events"]`` counts those runs once).
        min_clearance_m: smallest footprint clearance over the run, metres.
        frames: per-frame RGB pictures (empty unless requested).
        world: the world driven in.
        trajectory: (T + 1, 3) poses.
        surfaces: per material name of the non-navigable pixels seen, ``[pixels, of them planned on as
            navigable]`` summed over the frames (empty for the plain world); where a wrong mask goes wrong.
    """

    status: str
    rows: list[dict[str, Any]]
    collisions: int
    min_clearance_m: float
    frames: list[np.ndarray]
    world: World
    trajectory: np.ndarray
    surfaces: dict[str, list[int]] = dataclasses.field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary of the run (clearance None when no step was driven); ``mask_source`` is
        ``truth`` or ``predicted``, ``mean_mask_iou`` the mean over frames of the used mask's IoU; the
        predict step's time (SNE normals + predictor) is ``median_predict_ms`` (None on exact masks), and
        ``median_step_ms`` the median over frames of predict + plan. ``collisions`` counts the executed steps
        whose footprint touched non-navigable ground; ``collision_events`` the runs of consecutive such steps
        (driving over one obstacle touches it on several steps: a 4 m body over 2 m steps, up to 3).
        ``called_free_by_surface``: per material of the non-navigable pixels, the share the used mask called
        navigable (all frames); ``missed_free_share``: the share of navigable pixels it did not."""
        times = [r["plan_ms"] for r in self.rows]
        predict = [r["predict_ms"] for r in self.rows if r.get("predict_ms") is not None]
        step = [r["plan_ms"] + (r.get("predict_ms") or 0.0) for r in self.rows]
        clear = self.min_clearance_m if np.isfinite(self.min_clearance_m) else None
        hits = [bool(r["collision"]) for r in self.rows]
        events = sum(h and (i == 0 or not hits[i - 1]) for i, h in enumerate(hits))
        return {"status": self.status, "frames": len(self.rows), "collisions": self.collisions,
                "collision_events": events,
                "min_clearance_m": clear, "mask_source": self.rows[0]["mask_source"] if self.rows else None,
                "mean_mask_iou": float(np.mean([r["mask_iou"] for r in self.rows])) if self.rows else None,
                "distance_m": float(np.sum(
                    np.linalg.norm(np.diff(self.trajectory[:, :2], axis=0), axis=1))),
                "median_plan_ms": float(np.median(times)) if times else None,
                "median_predict_ms": float(np.median(predict)) if predict else None,
                "median_step_ms": float(np.median(step)) if step else None,
                "called_free_by_surface": {name: round(free / n, 4) for name, (n, free) in sorted(self.surfaces.items())
                                           if name != "free" and n},
                "missed_free_share": (round(1 - self.surfaces["free"][1] / self.surfaces["free"][0], 4)
                                      if self.surfaces.get("free", [0])[0] else None),
                "world": self.world.kind}


def view_of(world: World, pose: np.ndarray, rays: Rays, seed: int, key: int | str) -> View:
    """Render one frame of ``world`` from ``pose``: the plain world flat-shaded
    (:func:`psvnet.planner.scene.render_view`), the others with the datasets' shading, its image noise drawn
    from ``(seed, world, key)`` (:func:`psvnet.planner.worlds.render_world_view`)."""
    if world.kind == "plain":
        return render_view(world, pose, rays)
    from psvdata.synth.render import frame_rng
    from psvnet.planner.worlds import render_world_view

    return render_world_view(world, pose, rays, frame_rng(seed, f"route_{world.kind}", str(key)))


def mask_iou(mask: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two (H, W) navigable masks (1.0 when both are empty)."""
    mask, truth = mask.astype(bool), truth.astype(bool)
    union = int((mask | truth).sum())
    return float((mask & truth).sum() / union) if union else 1.0


def run_route(planner: Planner, config: RouteConfig, *, predictor: Predictor | None = None,
              keep_frames: bool = False, progress: bool = True) -> RouteResult:
    """Drive the synthetic route with the planner (module docstring).

    Args:
        planner: a planner whose camera resolution equals ``config.image_size``.
        predictor: predict step (see ``Predictor``): the mask planned on each frame; None plans on the
            rendered truth mask.
        keep_frames: also draw a picture per frame (camera view with primitives, SEDF of the used mask,
            top-down map).
    """
    size = (planner.camera.height, planner.camera.width)
    if size != tuple(config.image_size):
        raise ValueError(f"run_route: planner camera {size} differs from route image_size {config.image_size}")
    world = make_world(config)
    rays = Rays.from_camera(planner.camera)
    body = footprint(config)
    end = world.centreline[-1]
    arc_of_line = np.arange(len(world.centreline)) * world.res
    pose = np.zeros(3)
    poses, rows, frames = [pose], [], []
    collisions, min_clear, status = 0, float("inf"), "max_steps"
    surfaces: dict[str, list[int]] = {}
    memory = None
    bar = tqdm(range(config.max_steps), desc="route", unit="frame", disable=not progress)
    for t in bar:
        view = view_of(world, pose, rays, config.seed, t)
        mask, rgb = view.mask, view.rgb
        predict_ms = None
        if predictor is not None:
            t0 = time.perf_counter()
            predicted = np.asarray(predictor(rgb, sne_normals(view.depth, rays.K)))
            predict_ms = (time.perf_counter() - t0) * 1e3
            if predicted.shape != size:
                raise ValueError(f"run_route: predictor returned a mask of shape {predicted.shape}, expected {size}")
            mask = predicted.astype(np.uint8)
        if view.material is not None:
            count_surfaces(surfaces, view, mask)
        nearest = int(np.argmin(np.linalg.norm(world.centreline - pose[:2], axis=1)))
        carrot_s = arc_of_line[nearest] + config.lookahead_m
        carrot = world.centreline[min(int(round(carrot_s / world.res)), len(world.centreline) - 1)]
        if carrot_s > arc_of_line[-1]:  # beyond the end: keep the direction of the last segment
            carrot = end + (end - world.centreline[-2]) / world.res * (carrot_s - arc_of_line[-1])
        goal_v = to_vehicle(pose, carrot)
        t0 = time.perf_counter()
        result = planner.plan(mask, Goal(point=(float(goal_v[0]), float(goal_v[1]))), memory)
        plan_ms = (time.perf_counter() - t0) * 1e3
        row: dict[str, Any] = {"frame": t, "x_m": pose[0], "z_m": pose[1], "heading_deg": np.degrees(pose[2]),
                               "goal_x_m": goal_v[0], "goal_z_m": goal_v[1], "feasible": result.feasible,
                               "index": result.index, "curvature": result.chosen_curvature,
                               "cost": None, "collision_cost": None, "target_cost": None,
                               "n_feasible": int(result.feasible_mask.sum()), "clearance_m": None,
                               "collision": False, "mask_source": "truth" if predictor is None else "predicted",
                               "mask_iou": mask_iou(mask, view.mask), "plan_ms": plan_ms,
                               "predict_ms": predict_ms}
        if keep_frames:
            frames.append(_route_frame(planner, world, poses, rgb, mask, result, config, memory))
        if not result.feasible:
            rows.append(row)
            status = "stopped"
            break
        k = float(result.chosen_curvature)
        row.update(cost=float(result.cost[result.index]), collision_cost=float(result.collision_cost[result.index]),
                   target_cost=float(result.target_cost[result.index]))
        hit, step_clear = sweep(world, pose, k, config.step_m, body, config.check_every_m)
        row.update(clearance_m=step_clear, collision=hit)
        rows.append(row)
        collisions += int(hit)
        min_clear = min(min_clear, step_clear)
        pose = advance(pose, k, config.step_m)
        memory = planner.carry(result, k, config.step_m)
        poses.append(pose)
        bar.set_postfix(collisions=collisions, clearance=f"{min_clear:.2f}m")
        if np.linalg.norm(pose[:2] - end) <= config.goal_radius_m:
            status = "reached"
            break
    bar.close()
    return RouteResult(status, rows, collisions, min_clear, frames, world, np.array(poses), surfaces)


def count_surfaces(surfaces: dict[str, list[int]], view: View, mask: np.ndarray) -> None:
    """Add one frame to ``surfaces`` (see :class:`RouteResult`): its non-navigable pixels per material, and
    how many of them ``mask`` calls navigable; key ``free``: the navigable pixels and how many ``mask`` keeps."""
    from psvdata.synth.shading import MATERIALS

    truth, called = view.mask.astype(bool), mask.astype(bool)
    ids, counts = np.unique(view.material[~truth], return_counts=True)
    wrong = dict(zip(*np.unique(view.material[~truth & called], return_counts=True), strict=True))
    for mid, n in zip(ids, counts, strict=True):
        name = "sky" if mid < 0 else MATERIALS[int(mid)].name
        entry = surfaces.setdefault(name, [0, 0])
        entry[0] += int(n)
        entry[1] += int(wrong.get(mid, 0))
    entry = surfaces.setdefault("free", [0, 0])
    entry[0] += int(truth.sum())
    entry[1] += int((truth & called).sum())


def _route_frame(planner: Planner, world: World, poses: list[np.ndarray], rgb: np.ndarray, mask: np.ndarray,
                 result: PlanResult, config: RouteConfig, memory: np.ndarray | None) -> np.ndarray:
    """Camera view (the planned-on ``mask`` tinted green) with primitives above the SEDF, beside a top-down map
    of the world and the trajectory."""
    from psvnet.planner.figure import RED, plan_figure

    tinted = np.where(mask[..., None] == 1, 0.6 * rgb + (0.0, 0.4 * 255, 0.0), rgb).astype(np.uint8)
    panels = plan_figure(tinted, mask, planner, result, None, planner.sedf(mask, memory))
    height = panels.shape[0]
    rows, cols = np.nonzero(world.road)
    top, left = rows.min(), cols.min()
    crop = (slice(top, rows.max() + 1), slice(left, cols.max() + 1))
    view = cv2.cvtColor(world.navigable[crop] * 200 + world.road[crop].astype(np.uint8) * 40 + 15, cv2.COLOR_GRAY2RGB)
    origin = np.array(world.origin) + np.array([left, top]) * world.res
    width = max(2, int(0.3 / world.res))

    def cells(xz: np.ndarray) -> np.ndarray:
        return np.rint((xz - origin) / world.res * 8).astype(np.int32)  # 3 bits of sub-cell precision

    cv2.polylines(view, [cells(np.array([p[:2] for p in poses]))], False, (40, 90, 230), width, cv2.LINE_AA, shift=3)
    if result.index is not None:
        arc = to_world(poses[-1], planner.primitives.points[result.index])
        cv2.polylines(view, [cells(arc)], False, RED, width, cv2.LINE_AA, shift=3)
    body = to_world(poses[-1], footprint(config))
    cv2.fillConvexPoly(view, cv2.convexHull(cells(body)), (255, 160, 0), cv2.LINE_AA, shift=3)
    view = np.ascontiguousarray(view[::-1])  # z (forward) up
    scale = height / view.shape[0]
    view = cv2.resize(view, (max(1, round(view.shape[1] * scale)), height), interpolation=cv2.INTER_AREA)
    return np.hstack([panels, view])
