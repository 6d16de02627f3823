"""The planner camera's view of the synthetic route worlds: exact Z-depth, shaded RGB and the truth mask.

Decision: every route world is a :class:`psvdata.synth.raycast.Scene` (the primitives and the one nearest-hit
ray caster the datasets are rendered with), built in the caster's world frame (x forward, y left, z up). The
route's top-down world (:mod:`psvnet.planner.route`) is in metres ``(x right, z forward)``; a route point
``(x, z)`` at height ``h`` is the caster's ``(z, -x, h)``. The camera's rays are built in the vehicle frame G
(``x`` right, ``y`` down, ground ``y = 0``, ``z`` forward) with the ray direction ``d = M^-1 [u, v, 1]``
(``M`` the left 3x3 of the camera's ``P = K R [I | -C]``), so the ray parameter is the camera Z-depth; they
are turned into the caster's frame for the pose (:func:`cast`).

The plain world (:func:`render_view`): a flat ground plane and each obstacle a vertical cylinder (side wall
plus top cap), flat colours. The truth mask is what the camera sees: navigable where a pixel's nearest hit is
ground on the obstacle-free road (an obstacle's wall and top, and the ground it hides, are not navigable; sky
and off-road ground are not). The outdoor and indoor worlds (:mod:`psvnet.planner.worlds`) shade with the
datasets' materials (:func:`psvdata.synth.render.render_view`).
"""


from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psvdata.synth.raycast import Hits, Scene
from psvdata.synth.shading import mat
from psvnet.planner.camera import GroundCamera
from psvnet.planner.primitives import to_world
from psvnet.planner.world import World

SKY_RGB = (150, 190, 235)
GROUND_RGB = (165, 165, 160)  # off the road
ROAD_RGB = (85, 85, 90)
OBSTACLE_RGB = ((200, 60, 40), (225, 160, 30), (60, 120, 200), (150, 70, 180))
LIGHT = np.array([-0.4, -1.0, -0.5]) / np.linalg.norm([-0.4, -1.0, -0.5])  # towards the light, vehicle frame


@dataclass(frozen=True)
class Rays:
    """Camera rays of every pixel in the vehicle frame G.

    Attributes:
        origin: (3,) camera centre in G, metres (``(0, -camera_height, 0)`` for the planner's camera).
        dirs: (H, W, 3) directions scaled so that the ray parameter is the camera Z-depth in metres.
        K: (3, 3) intrinsics in pixels at (H, W) (for :func:`psvdata.geometry.sne_normals`).
        R: (3, 3) rotation G -> camera axes (``M = K R``).
    """

    origin: np.ndarray
    dirs: np.ndarray
    K: np.ndarray
    R: np.ndarray

    @classmethod
    def from_camera(cls, camera: GroundCamera) -> Rays:
        """Rays of ``camera`` (pixel centres at integer coordinates)."""
        M, p4 = camera.P[:, :3], camera.P[:, 3]
        u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
        pix = np.stack([u, v, np.ones_like(u)], -1)
        dirs = pix @ np.linalg.inv(M).T  # M d = [u, v, 1]: camera z of d is 1
        K = intrinsics(M)
        return cls(-np.linalg.solve(M, p4), dirs, K, np.linalg.solve(K, M))


def intrinsics(M: np.ndarray) -> np.ndarray:
    """(3, 3) upper-triangular K with positive diagonal and ``K[2, 2] = 1`` of ``M = K R`` (RQ decomposition)."""
    flip = np.eye(3)[::-1]
    q, r = np.linalg.qr((flip @ M).T)
    K = flip @ r.T @ flip
    K = K @ np.diag(np.sign(np.diag(K)))
    return K / K[2, 2]


@dataclass(frozen=True)
class View:
    """One rendered camera frame.

    Attributes:
        depth: (H, W) float32 camera Z-depth of the nearest hit, metres; 0 where the ray sees the sky.
        surface: (H, W) int16 what each pixel sees: -1 sky, 0 ground, k + 1 obstacle k.
        mask: (H, W) uint8 truth mask, 1 navigable (module docstring).
        rgb: (H, W, 3) uint8 shaded picture.
        material: (H, W) int16 material id (:data:`psvdata.synth.shading.MATERIAL_ID`) of the nearest hit,
            -1 sky; None for the plain world (flat-shaded, no materials).
    """

    depth: np.ndarray
    surface: np.ndarray
    mask: np.ndarray
    rgb: np.ndarray
    material: np.ndarray | None = None


def scene_from_vehicle(pose: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of vehicle-frame G vectors into the caster's world frame for ``pose`` (x, z, heading)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    # G (gx, gy, gz) -> route world (x, z) = (c gx + s gz, -s gx + c gz), up = -gy -> caster (z, -x, up)
    return np.array([[-s, 0.0, c], [-c, 0.0, -s], [0.0, -1.0, 0.0]])


def scene_point(xz: np.ndarray, height: float | np.ndarray = 0.0) -> np.ndarray:
    """Route-world points (..., 2) (x right, z forward) at ``height`` -> the caster's (..., 3) (x fwd, y left, z up)."""
    xz = np.asarray(xz, np.float64)
    return np.stack([xz[..., 1], -xz[..., 0], np.broadcast_to(height, xz.shape[:-1])], -1)


def route_point(points: np.ndarray) -> np.ndarray:
    """The caster's world points (..., 3) -> route-world (..., 2) (x right, z forward)."""
    return np.stack([-points[..., 1], points[..., 0]], -1)


def cast(scene: Scene, pose: np.ndarray, rays: Rays) -> tuple[Hits, np.ndarray, np.ndarray]:
    """Nearest hits of every pixel's ray from the vehicle at ``pose`` (3,) world (x, z, heading) in ``scene``.

    Returns:
        (hits of the (H*W,) rays, origin (3,) and directions (H*W, 3) in the caster's frame); ``hits.t`` is
        the camera Z-depth in metres (inf where nothing is hit).
    """
    A = scene_from_vehicle(pose)
    o = rays.origin
    origin = scene_point(to_world(pose, np.array([o[0], o[2]])), -o[1])
    dirs = rays.dirs.reshape(-1, 3) @ A.T
    return scene.cast(origin, dirs), origin, dirs


def plain_scene(world: World) -> Scene:
    """The plain world as caster primitives: the ground plane (object 0), then obstacle k (object k + 1)."""
    scene = Scene()
    scene.bands([], [0.0], [mat("road")], mat("curb"))
    for (x, z, radius), height in zip(world.obstacles, world.heights, strict=True):
        X, Y, _ = scene_point(np.array([x, z]))
        scene.cylinder(X, Y, radius, 0.0, height, mat("pole"))
    return scene


def render_view(world: World, pose: np.ndarray, rays: Rays) -> View:
    """Cast ``rays`` from the vehicle at ``pose`` (3,) world (x, z, heading) into the plain ``world``."""
    h, w = rays.dirs.shape[:2]
    scene = world.scene if world.scene is not None else plain_scene(world)
    hits, origin, dirs = cast(scene, pose, rays)
    t = hits.t.reshape(h, w)
    surface = hits.obj.reshape(h, w).astype(np.int16)  # -1 sky, 0 ground, k + 1 obstacle k
    normal = (hits.normal @ scene_from_vehicle(pose)).reshape(h, w, 3)  # back to G (A is a rotation)
    ground = surface == 0
    hit_xz = route_point(origin + np.where(np.isfinite(hits.t), hits.t, 0.0)[:, None] * dirs).reshape(h, w, 2)
    value = np.where(ground, world.lookup(np.where(ground[..., None], hit_xz, 0.0)), -1)
    mask = (value == 1).astype(np.uint8)
    rgb = np.empty((*mask.shape, 3), np.float64)
    rgb[:] = SKY_RGB
    rgb[ground] = GROUND_RGB
    rgb[ground & (value >= 0)] = ROAD_RGB  # the road, obstacle footprints included (hidden below the obstacles)
    for k in range(len(world.obstacles)):
        rgb[surface == k + 1] = OBSTACLE_RGB[k % len(OBSTACLE_RGB)]
    shade = np.where(surface > 0, 0.45 + 0.55 * np.clip(normal @ LIGHT, 0.0, 1.0), 1.0)
    rgb = np.clip(rgb * shade[..., None] + 0.5, 0, 255).astype(np.uint8)
    depth = np.where(surface >= 0, t, 0.0).astype(np.float32)
    return View(depth, surface, mask, rgb)
