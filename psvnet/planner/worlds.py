"""Route worlds whose free space geometry can see: an outdoor road between curbs, an indoor corridor.

Decision (how the worlds are built): the route centreline of :func:`psvnet.planner.world.centreline`
(straight, bend, straight, and a second bend: both ways when its sign differs) bounds a corridor of
``road_width_m``; everything is a primitive of the datasets' ray caster (:mod:`psvdata.synth.raycast`) on
one ground plane ``z = 0`` (material ``road`` / ``floor``), placed along the centreline in segments (boxes
turned to the local heading, overlapping so that no gap opens on the outside of a bend):

- ``outdoor``: on each side a raised verge (a grass box ``curb_height_m`` high reaching ``verge_width_m`` + 1.6 m
  from the road, its inner face the curb) covered in shrubs (ellipsoids every ``feature_every_m``, bumpy
  vegetation), then a boundary of walls, hedges or building fronts (``wall_height_m``, taller than the camera
  so that nothing beyond them is seen); parked cars (boxes ``parked_size_m``) against the curbs; posts
  (cylinders, taller than the camera) standing in the way; a wall across the road beyond the goal.
  Decision (issue 12): no flat paved verge and no obstacle lower than the camera. A flat verge is as flat as
  the road for the normals (only its curb face differs), and the road seen above a low bollard makes a hole
  in the free space that one polygon from the bottom border cannot hold; both made the predicted loop
  collide (README, "Navigating a new world", the previous world's figures).
- ``indoor``: walls ``wall_height_m`` high with doorways every ``feature_every_m`` on average (a recessed
  door behind a 3 cm sill), a ceiling, furniture (boxes ``parked_size_m``) against the walls, people
  (cylinders ``obstacle_radius_m`` x ``obstacle_height_m``) standing in the way; a wall beyond the goal.

The obstacles (cylinders, at ``obstacle_offset_m`` from the centreline) and the parked boxes alternate left
and right, evenly spaced between 22 % and 92 % of the route, never two at one place, so a path always
remains. The top-down raster (``World.navigable``) is the corridor minus the footprints of the obstacles; the
truth mask of a frame is navigable where the nearest hit is the ground material and its point is on a
navigable cell. Frames are shaded with the datasets' materials (:func:`psvdata.synth.render.render_view`, no
shadows) and carry their SNE path: the planner's predictor receives
:func:`psvdata.geometry.sne_normals` of the rendered depth.
"""

from __future__ import annotations

import cv2
import numpy as np

from psvdata.synth.camera import Pinhole
from psvdata.synth.raycast import Scene
from psvdata.synth.render import render_view as render_scene
from psvdata.synth.shading import MATERIAL_ID, mat
from psvnet.planner.primitives import to_world
from psvnet.planner.scene import Rays, View, route_point, scene_from_vehicle, scene_point
from psvnet.planner.world import RouteConfig, World, centreline, route_length

GROUND_MATERIAL = {"outdoor": "road", "indoor": "floor"}
VERGE_GRASS_M = 1.6  # outdoor: the vegetated verge reaches this far past verge_width_m, to the boundary
SEGMENT_M = {"outdoor": 2.0, "indoor": 0.5}  # length of the boxes that follow the centreline
OVERLAP_M = {"outdoor": 0.4, "indoor": 0.15}  # each box extends this far past its segment at both ends
FACADES = ((0.78, 0.70, 0.58), (0.70, 0.45, 0.36), (0.62, 0.62, 0.64), (0.86, 0.82, 0.72), (0.55, 0.50, 0.46))
CARS = ((0.75, 0.75, 0.78), (0.12, 0.12, 0.14), (0.60, 0.08, 0.07), (0.10, 0.18, 0.42), (0.88, 0.88, 0.86))
WOODS = ((0.55, 0.38, 0.22), (0.72, 0.58, 0.40), (0.35, 0.24, 0.16), (0.30, 0.30, 0.33), (0.20, 0.30, 0.45))
CLOTHES = ((0.60, 0.15, 0.12), (0.15, 0.20, 0.45), (0.25, 0.45, 0.25), (0.20, 0.20, 0.22), (0.80, 0.70, 0.30))


class _Frames:
    """Samples of the centreline: positions (M, 2), unit tangents and right normals, arc lengths."""

    def __init__(self, s: np.ndarray, line: np.ndarray) -> None:
        self.s, self.line = s, line
        tangent = np.gradient(line, axis=0)
        self.tangent = tangent / np.linalg.norm(tangent, axis=1, keepdims=True)
        self.right = np.stack([self.tangent[:, 1], -self.tangent[:, 0]], 1)

    def at(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(point, tangent, right) at arc length ``s``."""
        j = int(np.clip(np.searchsorted(self.s, s), 0, len(self.s) - 1))
        return self.line[j], self.tangent[j], self.right[j]


def _box(scene: Scene, centre: np.ndarray, tangent: np.ndarray, length: float, depth: float, z0: float, z1: float,
         material: int, tint=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Add a box centred at route point ``centre`` (2,), ``length`` along ``tangent``, ``depth`` across;
    returns its (4, 2) route-world footprint corners."""
    X, Y, _ = scene_point(centre)
    heading = np.arctan2(tangent[0], tangent[1])  # from +z towards +x
    half = np.array([length / 2, depth / 2])
    scene.box((X - half[0], Y - half[1], z0), (X + half[0], Y + half[1], z1), material, tint, yaw=-heading)
    right = np.array([tangent[1], -tangent[0]])
    return np.array([centre + a * tangent * half[0] + b * right * half[1] for a, b in
                     ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def _side_boxes(scene: Scene, frames: _Frames, s0: float, s1: float, inner: float, outer: float, z0: float,
                z1: float, material: int, kind: str, tint=(1.0, 1.0, 1.0)) -> None:
    """Boxes between lateral offsets ``inner`` and ``outer`` (signed, positive right) from ``s0`` to ``s1``."""
    seg = SEGMENT_M[kind]
    for a in np.arange(s0, s1, seg):
        b = min(a + seg, s1)
        p, t, r = frames.at((a + b) / 2)
        _box(scene, p + r * (inner + outer) / 2, t, b - a + 2 * OVERLAP_M[kind], abs(outer - inner), z0, z1,
             material, tint)


def make_scene_world(config: RouteConfig, margin_m: float = 12.0) -> World:
    """Build the ``outdoor`` or ``indoor`` world of ``config`` (module docstring)."""
    kind = config.world
    res = config.resolution_m
    rng = np.random.default_rng([int(config.seed), MATERIAL_ID[GROUND_MATERIAL[kind]]])
    back = config.vehicle_length_m + 3.0
    s_line, line = centreline(config, extra_m=margin_m, back_m=back)
    frames = _Frames(s_line, line)
    goal_s = route_length(config)
    half = config.road_width_m / 2
    reach = half + (config.verge_width_m + 2.5 if kind == "outdoor" else 0.6)  # outermost lateral offset
    lo = line.min(0) - reach - 2.0
    hi = line.max(0) + reach + 2.0
    shape = (int(np.ceil((hi[1] - lo[1]) / res)) + 1, int(np.ceil((hi[0] - lo[0]) / res)) + 1)

    def cells(xz: np.ndarray) -> np.ndarray:
        return np.rint((np.asarray(xz) - lo) / res * 8).astype(np.int32)  # 3 bits of sub-cell precision

    road = np.zeros(shape, np.uint8)
    cv2.polylines(road, [cells(line)], False, 1, max(1, round(config.road_width_m / res)), cv2.LINE_8, shift=3)
    scene = Scene()
    scene.bands([], [0.0], [mat(GROUND_MATERIAL[kind])], mat("curb"))
    s0, s1 = float(s_line[0]), float(s_line[-1])
    if kind == "outdoor":
        _outdoor_sides(scene, frames, s0, s1, half, config, rng)
        scene.meta["sun"] = np.array([0.35, 0.45, 0.82]) / np.linalg.norm([0.35, 0.45, 0.82])
    else:
        _indoor_sides(scene, frames, s0, s1, half, config, rng)
        scene.meta["sun"] = np.array([0.2, -0.1, 0.97]) / np.linalg.norm([0.2, -0.1, 0.97])
    # a wall across the corridor beyond the goal
    p, t, _ = frames.at(s1 - 0.5)
    wall_material, tint = (mat("building"), FACADES[0]) if kind == "outdoor" else (mat("wall"), (1.0, 1.0, 1.0))
    _box(scene, p, t, 1.0, 2 * reach + 2.0, 0.0, config.wall_height_m[1], wall_material, tint)

    navigable = road.copy()
    n_events = config.n_obstacles + config.n_parked
    along = np.linspace(0.22, 0.92, n_events) * goal_s if n_events else np.zeros(0)
    kinds = ["obstacle"] * config.n_obstacles + ["parked"] * config.n_parked
    order = np.argsort(np.arange(n_events) % 2 == 1, kind="stable") if n_events else []
    kinds = [kinds[i] for i in np.argsort(order)] if n_events else []  # obstacle, parked, obstacle, ... mixed
    obstacles, heights = [], []
    for i, (s, what) in enumerate(zip(along, kinds, strict=True)):
        p, t, r = frames.at(s)
        side = -1.0 if i % 2 == 0 else 1.0  # the first on the left
        if what == "obstacle":
            radius = rng.uniform(*config.obstacle_radius_m)
            height = rng.uniform(*config.obstacle_height_m)
            centre = p + side * rng.uniform(*config.obstacle_offset_m) * r
            X, Y, _ = scene_point(centre)
            if kind == "outdoor":
                scene.cylinder(X, Y, radius, 0.0, height, mat("pole"), (0.9, 0.55, 0.2))
            else:
                clothes = CLOTHES[int(rng.integers(len(CLOTHES)))]
                scene.cylinder(X, Y, radius, 0.0, height - 0.25, mat("person"), clothes)
                scene.ellipsoid((X, Y, height - 0.12), (0.11, 0.11, 0.13), mat("skin"))
            cv2.circle(navigable, tuple(int(v) for v in cells(centre)), int(round(radius / res * 8)), 0, -1,
                       cv2.LINE_8, shift=3)
            obstacles.append((centre[0], centre[1], radius))
            heights.append(height)
        else:
            scale = rng.uniform(0.8, 1.0, 3)
            depth, length, height = np.asarray(config.parked_size_m) * scale
            centre = p + side * (half - depth / 2 - 0.05) * r
            if kind == "outdoor":
                colour = CARS[int(rng.integers(len(CARS)))]
                corners = _box(scene, centre, t, length, depth, 0.15, 0.55 * height + 0.15, mat("car"), colour)
                _box(scene, centre, t, 0.55 * length, 0.92 * depth, 0.55 * height + 0.15, height, mat("car_cabin"),
                     colour)
            else:
                colour = WOODS[int(rng.integers(len(WOODS)))]
                corners = _box(scene, centre, t, length, depth, 0.0, height, mat("furniture"), colour)
            cv2.fillConvexPoly(navigable, cells(corners), 0, cv2.LINE_8, shift=3)
    clearance = cv2.distanceTransform(navigable, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * np.float32(res)
    route = (s_line >= -res / 2) & (s_line <= goal_s + res / 2)
    return World(navigable, clearance, road.astype(bool), line[route], (float(lo[0]), float(lo[1])), res,
                 np.array(obstacles, np.float64).reshape(-1, 3), np.array(heights, np.float64), scene, kind)


def _outdoor_sides(scene: Scene, frames: _Frames, s0: float, s1: float, half: float, config: RouteConfig,
                   rng: np.random.Generator) -> None:
    """Raised vegetated verges (curb faces, grass covered in shrubs), and walls / hedges / facades on both sides."""
    curb = rng.uniform(*config.curb_height_m)
    verge = config.verge_width_m
    for side in (-1.0, 1.0):
        inner, grass = side * half, side * (half + verge + VERGE_GRASS_M)
        _side_boxes(scene, frames, s0, s1, min(inner, grass), max(inner, grass), -1.0, curb, mat("grass"), "outdoor")
        for s in np.arange(s0 + rng.uniform(0, config.feature_every_m), s1, config.feature_every_m):
            p, _, r = frames.at(s)
            off = side * (half + rng.uniform(0.15, verge + VERGE_GRASS_M - 0.2))
            X, Y, _ = scene_point(p + off * r)
            radii = (rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.7), rng.uniform(0.2, 0.6))
            scene.ellipsoid((X, Y, curb), radii, mat("bush"), tuple(rng.uniform(0.8, 1.2, 3)))
        a = s0
        while a < s1:  # the boundary: facades, hedges and garden walls of seeded lengths
            b = min(a + rng.uniform(8.0, 20.0), s1)
            choice = rng.random()
            height = rng.uniform(*config.wall_height_m)
            material, tint = ((mat("building"), FACADES[int(rng.integers(len(FACADES)))]) if choice < 0.45 else
                              (mat("foliage"), (1.0, 1.0, 1.0)) if choice < 0.75 else (mat("fence"), (1.0, 1.0, 1.0)))
            _side_boxes(scene, frames, a, b, min(grass, grass + side * 0.6), max(grass, grass + side * 0.6), 0.0,
                        height, material, "outdoor", tint)
            a = b


def _indoor_sides(scene: Scene, frames: _Frames, s0: float, s1: float, half: float, config: RouteConfig,
                  rng: np.random.Generator) -> None:
    """Walls with doorways (a recessed door behind a sill) on both sides, and a ceiling."""
    top = rng.uniform(*config.wall_height_m)
    wall_tint = tuple(rng.uniform(0.85, 1.05, 3))
    for side in (-1.0, 1.0):
        inner, outer = side * half, side * (half + 0.3)
        doors = []
        s = s0 + rng.uniform(1.0, config.feature_every_m)
        while s < s1 - 2.0:
            doors.append((s, s + 0.9))
            s += 0.9 + rng.uniform(0.5, 1.5) * config.feature_every_m
        a = s0
        for d0, d1 in [*doors, (s1, s1)]:
            if d0 > a:
                _side_boxes(scene, frames, a, d0, min(inner, outer), max(inner, outer), 0.0, top, mat("wall"),
                            "indoor", wall_tint)
            if d1 > d0:
                p, t, r = frames.at((d0 + d1) / 2)
                colour = WOODS[int(rng.integers(len(WOODS)))]
                _box(scene, p + r * side * (half + 0.22), t, d1 - d0 + 0.1, 0.16, 0.0, min(top, 2.1),
                     mat("furniture"), colour)
                _box(scene, p + r * side * (half + 0.07), t, d1 - d0, 0.14, 0.0, 0.03, mat("furniture"), colour)
                if top > 2.1:  # lintel
                    _box(scene, p + r * (inner + outer) / 2, t, d1 - d0 + 0.1, 0.3, 2.1, top, mat("wall"), wall_tint)
            a = max(a, d1)
    lo = frames.line.min(0) - half - 2.0
    hi = frames.line.max(0) + half + 2.0
    corners = scene_point(np.array([lo, hi]))
    scene.box((corners[:, 0].min(), corners[:, 1].min(), top), (corners[:, 0].max(), corners[:, 1].max(), top + 0.1),
              mat("ceiling"))


def camera_of(pose: np.ndarray, rays: Rays) -> Pinhole:
    """The caster's pinhole camera of the planner camera (``rays``) on the vehicle at ``pose`` (x, z, heading)."""
    h, w = rays.dirs.shape[:2]
    R = rays.R @ scene_from_vehicle(pose).T  # caster world -> G -> camera
    o = rays.origin
    centre = scene_point(to_world(pose, np.array([o[0], o[2]])), -o[1])
    return Pinhole(rays.K, w, h, R, -R @ centre)


def render_world_view(world: World, pose: np.ndarray, rays: Rays, rng: np.random.Generator) -> View:
    """Render the ``outdoor`` / ``indoor`` world from the vehicle at ``pose`` (module docstring)."""
    cam = camera_of(pose, rays)
    view = render_scene(world.scene, cam, rng, shadows=False, haze_m=400.0 if world.kind == "outdoor" else 1e6,
                        noise=0.01)
    h, w = view.depth.shape
    hits = view.hits
    points = cam.centre + np.where(hits.hit, hits.t, 0.0)[:, None] * cam.rays()
    ground = (hits.material == mat(GROUND_MATERIAL[world.kind])).reshape(h, w)
    xz = route_point(points).reshape(h, w, 2)
    mask = (ground & (world.lookup(np.where(ground[..., None], xz, 0.0)) == 1)).astype(np.uint8)
    surface = np.where(hits.hit, hits.obj, -1).reshape(h, w).astype(np.int16)
    material = np.where(hits.hit, hits.material, -1).reshape(h, w).astype(np.int16)
    return View(view.depth, surface, mask, view.rgb, material)
