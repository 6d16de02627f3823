"""Procedural urban street scenes for the KITTI road and Cityscapes generators.

A straight road along world x (y left, z up, road surface at z = 0) with lanes and lane marks, a
sidewalk on each side raised by a curb (10-20 cm) or at road level, then grass verges (bumpy, see
``GRASS_ROUGHNESS_M``), trees, street lights, fences and rows of buildings; parked cars (never in the
ego lane) and moving cars (and, for Cityscapes, pedestrians).
Styles: ``um`` (urban marked, two lanes), ``umm`` (urban multiple marked, three or four lanes),
``uu`` (urban unmarked, narrow, sidewalk/verge coplanar with the road, no curb) and ``cityscapes``
(busier: more cars, pedestrians, sidewalks at road level in some frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psvdata.synth.raycast import Scene, Waves
from psvdata.synth.shading import mat

FACADES = ((0.78, 0.70, 0.58), (0.70, 0.45, 0.36), (0.62, 0.62, 0.64), (0.86, 0.82, 0.72), (0.55, 0.50, 0.46),
           (0.80, 0.76, 0.66), (0.66, 0.55, 0.42))
CAR_COLOURS = ((0.75, 0.75, 0.78), (0.12, 0.12, 0.14), (0.60, 0.08, 0.07), (0.10, 0.18, 0.42), (0.88, 0.88, 0.86),
               (0.35, 0.36, 0.38), (0.20, 0.32, 0.22), (0.72, 0.62, 0.30))
STYLES = ("um", "umm", "uu", "cityscapes")
EGO_Y = 0.0  # lateral position of the ego vehicle (metres)
PARKED_OFFSET_M = 1.05  # parked cars stand this far inside the road edge (centre line of the row)
# No row of parked cars within this lateral distance of the ego vehicle: half the ego width (0.9 m)
# + half a car (<= 0.95 m) + 0.35 m; a row closer than that would stand in the ego's own lane.
EGO_CLEARANCE_M = 2.2
# RMS bump height of grass (un-mown verges and lawns; wavelengths 0.25-0.9 m, see raycast.Waves): in
# LiDAR normals grass is rough, unlike the paved road and sidewalks.
GRASS_ROUGHNESS_M = (0.02, 0.04)


@dataclass(frozen=True)
class Street:
    """Layout facts of one street scene.

    Attributes:
        road: (y_right, y_left) lateral road edges in metres (the ego vehicle drives near y = 0).
        curb: (right, left) curb heights in metres (0 = sidewalk coplanar with the road).
        ego_y: lateral position of the ego vehicle.
    """

    road: tuple[float, float]
    curb: tuple[float, float]
    ego_y: float


def street_scene(rng: np.random.Generator, style: str) -> tuple[Scene, Street]:
    """Build a random street scene of ``style`` (one of ``STYLES``)."""
    if style not in STYLES:
        raise ValueError(f"street_scene: style must be one of {STYLES}, got {style!r}")
    scene = Scene()
    busy = style == "cityscapes"
    marks: list[tuple[float, float, bool]] = []
    if style == "uu":
        width = rng.uniform(4.5, 6.5)
        right = -width * rng.uniform(0.35, 0.5)
        left = right + width
        curbs = (0.0, 0.0)
    else:
        lanes = {"um": 2, "umm": int(rng.integers(3, 5)), "cityscapes": int(rng.integers(2, 5))}[style]
        lane_w = rng.uniform(3.0, 3.6)
        ego_lane = 0 if style == "um" else int(rng.integers(0, lanes))
        right = -lane_w / 2 - ego_lane * lane_w - rng.uniform(0.2, 0.7)
        left = right + lanes * lane_w + rng.uniform(0.4, 1.2)
        first = right + (left - right - lanes * lane_w) / 2
        if not (busy and rng.random() < 0.25):
            for k in range(1, lanes):
                marks.append((first + k * lane_w, 0.15, True))
            marks += [(right + 0.3, 0.15, False), (left - 0.3, 0.15, False)]
        level = busy and rng.random() < 0.3
        curbs = tuple(0.0 if level else float(rng.uniform(0.10, 0.20)) for _ in range(2))
    scene.meta["marks"] = marks
    sw = (rng.uniform(1.5, 4.0), rng.uniform(1.5, 4.0))
    verge = tuple("grass" if rng.random() < (0.5 if style == "uu" else 0.3) else "sidewalk" for _ in range(2))
    edges = [right - sw[0], right, left, left + sw[1]]
    heights = [curbs[0], curbs[0], 0.0, curbs[1], curbs[1]]
    far = ["grass" if rng.random() < 0.5 else "sidewalk" for _ in range(2)]
    surfaces = [far[0], verge[0], "road", verge[1], far[1]]
    roughness = [rng.uniform(*GRASS_ROUGHNESS_M) if m == "grass" else 0.0 for m in surfaces]
    scene.bands(edges, heights, [mat(m) for m in surfaces], mat("curb"), roughness=roughness,
                waves=Waves.random(rng))

    for side, sign in ((0, -1.0), (1, 1.0)):
        edge = right if side == 0 else left
        outer = edge + sign * sw[side]
        h = curbs[side]
        if rng.random() < (0.85 if busy else 0.65):
            _buildings(scene, rng, outer + sign * rng.uniform(0.0, 3.0), sign, h)
        else:
            _trees(scene, rng, outer + sign * rng.uniform(1.0, 6.0), sign, h, spacing=(4.0, 9.0), x0=-5.0)
        if verge[side] == "grass" or rng.random() < 0.4:
            _trees(scene, rng, edge + sign * sw[side] * 0.6, sign, h, spacing=(8.0, 16.0), x0=0.0)
        x = rng.uniform(5.0, 20.0)
        while x < 120.0:
            scene.cylinder(x, edge + sign * 0.5, 0.08, h, h + rng.uniform(6.0, 8.0), mat("pole"))
            x += rng.uniform(25.0, 40.0)
        if busy and rng.random() < 0.3:
            scene.box((0.0, min(outer, outer + sign * 0.08), h), (80.0, max(outer, outer + sign * 0.08), h + 1.0),
                      mat("fence"))
        parked_y = edge - sign * PARKED_OFFSET_M
        if rng.random() < (0.7 if busy else 0.45) and abs(parked_y - EGO_Y) >= EGO_CLEARANCE_M:
            _parked_cars(scene, rng, parked_y, rng.uniform(3.0, 15.0), rng.uniform(40.0, 90.0))
        if busy:
            for _ in range(int(rng.integers(2, 7))):
                px, py = rng.uniform(4.0, 45.0), edge + sign * rng.uniform(0.5, sw[side] - 0.3)
                _person(scene, rng, px, py, h)
    n_moving = int(rng.integers(2, 7)) if busy else int(rng.integers(0, 4))
    for _ in range(n_moving):
        y = rng.uniform(right + 1.2, left - 1.2)
        x = rng.uniform(9.0, 70.0)
        if abs(y) < 1.6 and x < 15.0:
            continue
        _car(scene, rng, x, y, rng.normal(0.0, 0.02))
    sun_el, sun_az = rng.uniform(np.deg2rad(25), np.deg2rad(65)), rng.uniform(0, 2 * np.pi)
    scene.meta["sun"] = np.array([np.cos(sun_el) * np.cos(sun_az), np.cos(sun_el) * np.sin(sun_az), np.sin(sun_el)])
    scene.meta["clouds"] = float(rng.uniform(0.2, 0.7))
    return scene, Street((right, left), (float(curbs[0]), float(curbs[1])), EGO_Y)


def _buildings(scene: Scene, rng: np.random.Generator, front: float, sign: float, z0: float) -> None:
    x = rng.uniform(-40.0, -10.0)
    while x < 200.0:
        length = rng.uniform(8.0, 30.0)
        depth = rng.uniform(10.0, 16.0)
        height = rng.uniform(6.0, 22.0)
        setback = rng.uniform(0.0, 1.0) if rng.random() < 0.5 else 0.0
        y_near, y_far = front + sign * setback, front + sign * (setback + depth)
        scene.box((x, min(y_near, y_far), z0 - 0.5), (x + length, max(y_near, y_far), z0 + height), mat("building"),
                  tint=np.array(FACADES[int(rng.integers(len(FACADES)))]) * rng.uniform(0.85, 1.1))
        x += length + (rng.uniform(2.0, 8.0) if rng.random() < 0.3 else 0.0)


def _trees(scene: Scene, rng: np.random.Generator, y: float, sign: float, z0: float, spacing: tuple[float, float],
           x0: float) -> None:
    x = x0 + rng.uniform(0.0, spacing[1])
    while x < 120.0:
        yy = y + sign * rng.uniform(-0.3, 0.8)
        trunk = rng.uniform(1.8, 3.0)
        scene.cylinder(x, yy, rng.uniform(0.12, 0.22), z0, z0 + trunk + 0.5, mat("trunk"))
        r = rng.uniform(1.5, 3.2)
        scene.ellipsoid((x, yy, z0 + trunk + r * 0.8), (r, r, r * rng.uniform(0.8, 1.2)), mat("foliage"),
                        tint=np.ones(3) * rng.uniform(0.8, 1.2))
        x += rng.uniform(*spacing)


def _car(scene: Scene, rng: np.random.Generator, x: float, y: float, yaw: float) -> None:
    length, width = rng.uniform(3.9, 4.9), rng.uniform(1.7, 1.9)
    colour = CAR_COLOURS[int(rng.integers(len(CAR_COLOURS)))]
    body_top = rng.uniform(0.85, 1.0)
    scene.box((x - length / 2, y - width / 2, 0.12), (x + length / 2, y + width / 2, body_top), mat("car"), colour, yaw)
    cab = length * rng.uniform(0.45, 0.6)
    cx = x - length * rng.uniform(0.0, 0.1)
    scene.box((cx - cab / 2, y - width / 2 + 0.1, body_top), (cx + cab / 2, y + width / 2 - 0.1,
              body_top + rng.uniform(0.45, 0.6)), mat("car_cabin"), colour, yaw)


def _parked_cars(scene: Scene, rng: np.random.Generator, y: float, x0: float, x1: float) -> None:
    x = x0
    while x < x1:
        if rng.random() < 0.8:
            _car(scene, rng, x, y + rng.normal(0.0, 0.1), rng.normal(0.0, 0.03))
        x += rng.uniform(5.2, 8.0)


def _person(scene: Scene, rng: np.random.Generator, x: float, y: float, z0: float) -> None:
    colour = rng.uniform(0.1, 0.9, 3)
    tall = rng.uniform(1.35, 1.55)
    scene.cylinder(x, y, rng.uniform(0.18, 0.25), z0, z0 + tall, mat("person"), colour)
    scene.ellipsoid((x, y, z0 + tall + 0.14), (0.1, 0.1, 0.13), mat("skin"))
