"""The route world's data: its configuration (:class:`RouteConfig`), the rasterised world (:class:`World`) and
the route's centreline (:func:`centreline`, :func:`route_length`).

One home for what :mod:`psvnet.planner.route` (the plain world, the receding-horizon loop),
:mod:`psvnet.planner.worlds` (the outdoor and indoor worlds) and :mod:`psvnet.planner.scene` (the ray cast
view) all read, so that none of them imports another in a circle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psvdata.errors import ConfigError
from psvdata.synth.raycast import Scene

WORLDS = ("plain", "outdoor", "indoor")

@dataclass(frozen=True)
class RouteConfig:
    """Synthetic route and receding-horizon run (``params.yaml`` section ``planner.route``).

    Attributes:
        image_size: (H, W) of the rendered frames (the planner's camera is resized to it).
        resolution_m: world raster cell size, metres.
        road_width_m: corridor width, metres.
        straight_m: length of the first and last straight, metres.
        bend_deg: heading change of the bend (positive right), degrees.
        bend_length_m: arc length of the bend, metres.
        n_obstacles: obstacles along the route (alternately left and right).
        obstacle_radius_m: (min, max) obstacle radius, metres.
        obstacle_height_m: (min, max) obstacle height, metres (above the camera's height, an obstacle hides all
            the ground behind it, and the free space keeps one run per image column).
        obstacle_offset_m: (min, max) lateral offset of an obstacle centre from the centreline, metres.
        step_m: distance driven per frame along the chosen arc, metres.
        lookahead_m: distance of the goal point ahead along the centreline, metres.
        goal_radius_m: the run ends when the vehicle is this close to the route's end, metres.
        max_steps: frame limit.
        vehicle_width_m, vehicle_length_m, front_overhang_m: the footprint (see module docstring).
        check_every_m: collision-check spacing along each executed step, metres.
        seed: obstacle placement seed (the run's route when ``seeds`` is empty).
        world: ``plain`` (a painted road on a flat plain, flat colours), ``outdoor`` (a road between curbs,
            raised verges under shrubs, walls and hedges, parked cars, posts) or ``indoor`` (a corridor between
            walls with doorways, furniture, people); :mod:`psvnet.planner.worlds`.
        second_bend_deg: heading change of a second bend (0: none) after a middle straight of ``straight_m``
            (negative with a positive ``bend_deg``: the route bends both ways).
        curb_height_m: (min, max) height of the raised verge beside the road (outdoor), metres.
        verge_width_m: width of the raised verge (outdoor: grass under shrubs; the wall stands 1.6 m further), metres.
        wall_height_m: (min, max) height of the walls, hedges and buildings bounding the world, metres.
        n_parked: boxes standing against the road edge / wall (outdoor: parked cars, indoor: furniture).
        parked_size_m: (depth across, length along, height) of those boxes, metres (each scaled by a seeded
            factor in [0.8, 1.0]).
        feature_every_m: spacing of the shrubs (outdoor) or doorways (indoor) along each side, metres.
        seeds: the route seeds a multi-seed run drives (the test routes; ``psvnet plan --route --seeds``).
        train_seeds: the route seeds whose frames make the unlabelled training set (never the test seeds).
        frame_jitter_deg: heading jitter (uniform +-) of the training frames around the driven poses, degrees.
        depth_scale: depth PNG value per metre of the written training frames (INDOOR raw layout).
    """

    image_size: tuple[int, int] = (188, 621)
    resolution_m: float = 0.05
    road_width_m: float = 8.0
    straight_m: float = 25.0
    bend_deg: float = 30.0
    bend_length_m: float = 30.0
    n_obstacles: int = 4
    obstacle_radius_m: tuple[float, float] = (0.5, 0.8)
    obstacle_height_m: tuple[float, float] = (1.0, 1.5)
    obstacle_offset_m: tuple[float, float] = (1.2, 2.2)
    step_m: float = 2.0
    lookahead_m: float = 15.0
    goal_radius_m: float = 3.0
    max_steps: int = 60
    vehicle_width_m: float = 1.8
    vehicle_length_m: float = 4.0
    front_overhang_m: float = 2.0
    check_every_m: float = 0.25
    seed: int = 0
    world: str = "plain"
    second_bend_deg: float = 0.0
    curb_height_m: tuple[float, float] = (0.12, 0.15)
    verge_width_m: float = 1.5
    wall_height_m: tuple[float, float] = (2.0, 4.0)
    n_parked: int = 0
    parked_size_m: tuple[float, float, float] = (1.8, 4.2, 1.5)
    feature_every_m: float = 1.5
    seeds: tuple[int, ...] = ()
    train_seeds: tuple[int, ...] = ()
    frame_jitter_deg: float = 0.0
    depth_scale: float = 1000.0

    def __post_init__(self) -> None:
        positive = ("resolution_m", "road_width_m", "straight_m", "bend_length_m", "step_m", "lookahead_m",
                    "goal_radius_m", "vehicle_width_m", "vehicle_length_m", "check_every_m")
        bad = [name for name in positive if not getattr(self, name) > 0]
        if bad:
            raise ConfigError(f"planner.route: {bad} must be > 0")
        if self.max_steps < 1 or self.n_obstacles < 0 or min(self.image_size) < 1:
            raise ConfigError("planner.route: max_steps must be >= 1, n_obstacles >= 0, image_size (H, W) > 0")
        if self.world not in WORLDS:
            raise ConfigError(f"planner.route: world must be one of {WORLDS}, got {self.world!r}")
        if self.n_parked < 0 or self.verge_width_m < 0 or self.feature_every_m <= 0 or self.depth_scale <= 0:
            raise ConfigError("planner.route: n_parked and verge_width_m must be >= 0, feature_every_m and "
                              "depth_scale > 0")
        if len(self.parked_size_m) != 3 or min(self.parked_size_m) <= 0:
            raise ConfigError(f"planner.route: parked_size_m must be 3 lengths > 0, got {self.parked_size_m}")
        if set(self.seeds) & set(self.train_seeds):
            raise ConfigError(f"planner.route: train_seeds {list(self.train_seeds)} must not repeat a test seed "
                              f"of seeds {list(self.seeds)} (the test route is never trained on)")
        for name in ("obstacle_radius_m", "obstacle_height_m", "obstacle_offset_m", "curb_height_m",
                     "wall_height_m"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ConfigError(f"planner.route: {name} must be (min, max) with 0 <= min <= max, got {(lo, hi)}")


@dataclass(frozen=True)
class World:
    """Rasterised top-down world.

    Attributes:
        navigable: (R, C) uint8 1 = road free of obstacles; cell (r, c) centre at world
            ``x = x0 + c * res``, ``z = z0 + r * res``.
        clearance_m: (R, C) float32 distance of each navigable cell to the nearest non-navigable one, metres.
        road: (R, C) bool road (obstacles included).
        centreline: (M, 2) world (x, z) of the route's centreline from start to goal, spaced ``res``.
        origin: (x0, z0) metres; res: cell size in metres.
        obstacles: (K, 3) world (x, z, radius) of the obstacles.
        heights: (K,) obstacle heights, metres.
        scene: the world as ray-caster primitives (:mod:`psvnet.planner.scene`).
        kind: ``plain``, ``outdoor`` or ``indoor`` (``RouteConfig.world``).
    """

    navigable: np.ndarray
    clearance_m: np.ndarray
    road: np.ndarray
    centreline: np.ndarray
    origin: tuple[float, float]
    res: float
    obstacles: np.ndarray
    heights: np.ndarray
    scene: Scene | None = None
    kind: str = "plain"

    def lookup(self, xz: np.ndarray) -> np.ndarray:
        """(...) int8 at world points (..., 2): 1 navigable road, 0 obstacle, -1 off the road or outside the world."""
        r, c, inside = self._cells(xz)
        value = self.navigable[r, c].astype(np.int8)
        return np.where(inside & self.road[r, c], value, np.int8(-1))

    def clearance(self, xz: np.ndarray) -> np.ndarray:
        """(...) metres of clearance at world points (0 outside the world)."""
        r, c, inside = self._cells(xz)
        return np.where(inside, self.clearance_m[r, c], 0.0)

    def _cells(self, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = np.rint((xz[..., 0] - self.origin[0]) / self.res).astype(np.intp)
        r = np.rint((xz[..., 1] - self.origin[1]) / self.res).astype(np.intp)
        rows, cols = self.navigable.shape
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        return np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1), inside


def route_length(config: RouteConfig) -> float:
    """Arc length of the route from its start to its goal, metres."""
    second = config.straight_m + config.bend_length_m if config.second_bend_deg else 0.0
    return 2 * config.straight_m + config.bend_length_m + second


def centreline(config: RouteConfig, extra_m: float = 0.0, back_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The route centreline through (0, 0) heading ``+z``: straight, bend, straight (and with a second bend:
    bend, straight).

    Args:
        extra_m: extension beyond the route's end, metres.
        back_m: extension behind the start, metres.

    Returns:
        s: (M,) arc length from the start (negative behind it), spaced ``resolution_m``;
        xz: (M, 2) world (x, z) in metres.
    """
    res = config.resolution_m
    total = route_length(config) + extra_m
    s = np.arange(-back_m, total + res / 2, res)
    heading = np.zeros_like(s)
    start = config.straight_m
    for bend in (config.bend_deg, config.second_bend_deg):
        if bend:
            k = np.radians(bend) / config.bend_length_m
            heading += np.clip(k * (s - start), min(0.0, np.radians(bend)), max(0.0, np.radians(bend)))
        start += config.bend_length_m + config.straight_m
    mid = heading - 0.5 * np.diff(heading, prepend=heading[0])  # midpoint rule for the integral
    ds = np.diff(s, prepend=s[0])
    xz = np.stack([np.cumsum(np.sin(mid) * ds), s[0] + np.cumsum(np.cos(mid) * ds)], -1)
    return s, xz
