"""The planner camera's view of the synthetic route world: exact Z-depth, shaded RGB and the truth mask.

Decision: the world of :mod:`psvnet.planner.route` in the vehicle frame G (``x`` right, ``y`` down, ground plane
``y = 0``, ``z`` forward; metres) with each obstacle a vertical cylinder (its footprint's radius, its height)
standing on the ground: side wall plus top cap. Rays are cast in closed form (plane and cylinder intersections,
vectorised over all pixels; the obstacles are few, so each one is tested against every ray). With the ray
direction ``d = M^-1 [u, v, 1]`` (``M`` the left 3x3 of the camera's ``P = K R [I | -C]``) the ray parameter is
the camera Z-depth directly. ``psvdata.synth.raycast`` casts the same primitives but in a z-up, x-forward
frame with bounding-cone culling meant for hundreds of objects; the closed form here is shorter and exact.

The truth mask is what the camera sees: navigable where a pixel's nearest hit is ground on the obstacle-free
road (an obstacle's wall and top, and the ground it hides, are not navigable; sky and off-road ground are not).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from psvnet.planner.camera import GroundCamera
from psvnet.planner.primitives import to_vehicle, to_world

if TYPE_CHECKING:
    from psvnet.planner.route import World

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
    """

    origin: np.ndarray
    dirs: np.ndarray
    K: np.ndarray

    @classmethod
    def from_camera(cls, camera: GroundCamera) -> Rays:
        """Rays of ``camera`` (pixel centres at integer coordinates)."""
        M, p4 = camera.P[:, :3], camera.P[:, 3]
        u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
        pix = np.stack([u, v, np.ones_like(u)], -1)
        dirs = pix @ np.linalg.inv(M).T  # M d = [u, v, 1]: camera z of d is 1
        return cls(-np.linalg.solve(M, p4), dirs, intrinsics(M))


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
    """

    depth: np.ndarray
    surface: np.ndarray
    mask: np.ndarray
    rgb: np.ndarray


def render_view(world: World, pose: np.ndarray, rays: Rays) -> View:
    """Cast ``rays`` from the vehicle at ``pose`` (3,) world (x, z, heading) into ``world``."""
    o, d = rays.origin, rays.dirs
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dy > 1e-12, -o[1] / dy, np.inf)  # ground plane y = 0
    surface = np.where(np.isfinite(t), 0, -1).astype(np.int16)
    normal = np.zeros(d.shape)  # of the obstacle hits, for shading
    centres = to_vehicle(pose, world.obstacles[:, :2]) if len(world.obstacles) else np.zeros((0, 2))
    a = dx**2 + dz**2
    for k, ((cx, cz), radius, height) in enumerate(zip(centres, world.obstacles[:, 2], world.heights, strict=True)):
        qx, qz = o[0] - cx, o[2] - cz
        b = qx * dx + qz * dz
        disc = b**2 - a * (qx**2 + qz**2 - radius**2)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_wall = (-b - np.sqrt(disc)) / a  # entry of the infinite cylinder
            y_wall = o[1] + t_wall * dy
            wall = (disc >= 0) & (t_wall > 0) & (y_wall <= 0) & (y_wall >= -height)
            t_top = np.where(dy > 1e-12, (-height - o[1]) / dy, np.nan)
            top = (t_top > 0) & ((o[0] + t_top * dx - cx) ** 2 + (o[2] + t_top * dz - cz) ** 2 <= radius**2)
        t_hit = np.where(wall, t_wall, np.where(top, t_top, np.inf))
        nearer = t_hit < t
        t = np.where(nearer, t_hit, t)
        surface[nearer] = k + 1
        with np.errstate(invalid="ignore"):
            radial = np.stack([o[0] + t_hit * dx - cx, np.zeros_like(dx), o[2] + t_hit * dz - cz], -1) / radius
        normal[nearer] = np.where(wall[..., None], radial, (0.0, -1.0, 0.0))[nearer]
    ground = surface == 0
    hit_xz = np.stack([o[0] + t * dx, o[2] + t * dz], -1)
    value = np.where(ground, world.lookup(to_world(pose, np.where(ground[..., None], hit_xz, 0.0))), -1)
    mask = (value == 1).astype(np.uint8)
    rgb = np.empty((*mask.shape, 3), np.float64)
    rgb[:] = SKY_RGB
    rgb[ground] = GROUND_RGB
    rgb[ground & (value >= 0)] = ROAD_RGB  # the road, obstacle footprints included (hidden below the obstacles)
    for k in range(len(centres)):
        rgb[surface == k + 1] = OBSTACLE_RGB[k % len(OBSTACLE_RGB)]
    shade = np.where(surface > 0, 0.45 + 0.55 * np.clip(normal @ LIGHT, 0.0, 1.0), 1.0)
    rgb = np.clip(rgb * shade[..., None] + 0.5, 0, 255).astype(np.uint8)
    depth = np.where(surface >= 0, t, 0.0).astype(np.float32)
    return View(depth, surface, mask, rgb)

