"""Materials, procedural textures, sky and Lambertian shading of ray-cast hits into an 8-bit RGB image.

Textures are functions of the world position of each hit (so they stay fixed on surfaces): value
noise for asphalt, grass, dirt and foliage; paving joints on sidewalks; window grids on facades;
dashed or solid lane marks from ``scene.meta["marks"]``; glass and tyres on cars. Shading is
``albedo * (ambient(n) + sun * max(0, n . s) * lit)`` with optional hard shadows, distance haze
towards the horizon colour, and mild sensor noise.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from psvdata.synth.raycast import Bins, Hits, Scene


@dataclass(frozen=True)
class Material:
    """A surface material: name, base RGB albedo in [0, 1], texture kind and LiDAR reflectance."""

    name: str
    colour: tuple[float, float, float]
    texture: str
    reflectance: float


MATERIALS = (
    Material("road", (0.30, 0.30, 0.31), "asphalt", 0.12),
    Material("sidewalk", (0.58, 0.56, 0.53), "paving", 0.25),
    Material("curb", (0.66, 0.65, 0.62), "concrete", 0.30),
    Material("grass", (0.30, 0.45, 0.16), "grass", 0.40),
    Material("building", (1.0, 1.0, 1.0), "facade", 0.25),
    Material("car", (1.0, 1.0, 1.0), "car", 0.35),
    Material("car_cabin", (1.0, 1.0, 1.0), "cabin", 0.20),
    Material("foliage", (0.18, 0.34, 0.10), "foliage", 0.45),
    Material("trunk", (0.30, 0.22, 0.15), "bark", 0.30),
    Material("pole", (0.45, 0.46, 0.48), "plain", 0.50),
    Material("person", (1.0, 1.0, 1.0), "plain", 0.30),
    Material("skin", (0.80, 0.62, 0.50), "plain", 0.30),
    Material("fence", (0.55, 0.50, 0.45), "concrete", 0.30),
    Material("ego", (0.12, 0.13, 0.15), "plain", 0.10),
    Material("dirt", (0.52, 0.42, 0.30), "dirt", 0.30),
    Material("offroad", (0.42, 0.44, 0.22), "meadow", 0.40),
    Material("rock", (0.50, 0.48, 0.45), "rock", 0.35),
    Material("bush", (0.22, 0.36, 0.12), "foliage", 0.45),
    Material("floor", (0.62, 0.48, 0.33), "wood", 0.30),
    Material("wall", (0.86, 0.84, 0.78), "plaster", 0.60),
    Material("ceiling", (0.92, 0.92, 0.90), "plaster", 0.60),
    Material("furniture", (1.0, 1.0, 1.0), "plain", 0.40),
)
_GAMMA_LUT = (np.linspace(0.0, 1.0, 1024) ** (1 / 1.15) * 255.0 + 0.5).astype(np.uint8)
MATERIAL_ID = {m.name: i for i, m in enumerate(MATERIALS)}
REFLECTANCE = np.array([m.reflectance for m in MATERIALS])


def mat(name: str) -> int:
    """Material id of ``name``."""
    return MATERIAL_ID[name]


@functools.cache
def _lattice() -> np.ndarray:
    """(256 * 256,) float32 fixed random lattice values in [0, 1] (built on first use)."""
    return np.random.default_rng(20231).random(256 * 256).astype(np.float32)


def value_noise(xy: np.ndarray, scale: float, seed: int = 0) -> np.ndarray:
    """Smooth value noise in [0, 1] at points ``xy`` (M, 2) with a lattice of ``scale`` metres.

    Lattice values come from a fixed 256 x 256 table (periodic, 256 cells), shifted by ``seed``.
    """
    table = _lattice()
    p = (xy / scale).astype(np.float32)
    i = np.floor(p)
    f = p - i
    f = f * f * (3 - 2 * f)
    ix = (i[:, 0].astype(np.int64) + seed * 7919) & 255
    iy = (i[:, 1].astype(np.int64) + seed * 104729) & 255
    k = iy * 256 + ix
    k1 = iy * 256 + ((ix + 1) & 255)
    k2 = ((iy + 1) & 255) * 256
    a, b = table.take(k), table.take(k1)
    c, d = table.take(k2 + ix), table.take(k2 + ((ix + 1) & 255))
    fx, fy = f[:, 0], f[:, 1]
    top = a + (b - a) * fx
    return top + (c + (d - c) * fx - top) * fy


def fbm(xy: np.ndarray, scale: float, octaves: int = 3, seed: int = 0) -> np.ndarray:
    """Fractal value noise in about [0, 1]: ``octaves`` octaves from ``scale`` metres down."""
    total, amp, norm = 0.0, 1.0, 0.0
    for k in range(octaves):
        total = total + amp * value_noise(xy, scale / 2**k, seed + 17 * k)
        norm += amp
        amp *= 0.5
    return total / norm


def surface_uv(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(M, 2) texture coordinates: (x, y) on horizontal faces, (along, z) on vertical ones."""
    horizontal = np.abs(normals[:, 2]) > 0.7
    along = np.where(np.abs(normals[:, 0]) > np.abs(normals[:, 1]), points[:, 1], points[:, 0])
    u = np.where(horizontal, points[:, 0], along)
    v = np.where(horizontal, points[:, 1], points[:, 2])
    return np.stack([u, v], axis=1)


def lane_mark_mask(points: np.ndarray, marks: list[tuple[float, float, bool]]) -> np.ndarray:
    """(M,) bool: road points on a lane mark; ``marks`` = [(y centre, width, dashed)], dashes 3 m / 6 m."""
    on = np.zeros(points.shape[0], bool)
    for yc, width, dashed in marks:
        m = np.abs(points[:, 1] - yc) < width / 2
        if dashed:
            m &= np.mod(points[:, 0], 9.0) < 3.0
        on |= m
    return on


def albedo(scene: Scene, hits: Hits, idx: np.ndarray, points: np.ndarray, seed: int) -> np.ndarray:
    """(M, 3) albedo of the hits ``idx`` at world ``points`` (M, 3)."""
    out = np.zeros((idx.size, 3), np.float32)
    points = points.astype(np.float32)
    materials = hits.material[idx]
    normals = hits.normal[idx]
    tints = np.array([o.tint for o in scene.objects]) if scene.objects else np.ones((1, 3))
    for m in np.unique(materials):
        sel = np.flatnonzero(materials == m)
        mt = MATERIALS[m]
        p, n = points[sel], normals[sel]
        tint = tints[hits.obj[idx[sel]]]
        base = np.asarray(mt.colour) * tint
        uv = surface_uv(p, n)
        tex = mt.texture
        if tex == "asphalt":
            g = 0.80 + 0.35 * fbm(uv, 0.6, 2, seed) + 0.15 * value_noise(uv, 0.05, seed + 3)
            col = base * g[:, None]
            patch = value_noise(uv, 7.0, seed + 5) > 0.72
            col[patch] *= 0.82
            mark = lane_mark_mask(p, scene.meta.get("marks", []))
            col[mark] = (0.86, 0.86, 0.82)
        elif tex == "paving":
            joint = (np.mod(uv[:, 0], 0.5) < 0.02) | (np.mod(uv[:, 1], 0.5) < 0.02)
            g = 0.9 + 0.2 * value_noise(np.floor(uv / 0.5), 1.0, seed + 7)
            col = base * (g * np.where(joint, 0.75, 1.0))[:, None]
        elif tex in ("concrete", "plaster"):
            col = base * (0.9 + 0.15 * fbm(uv, 1.0, 2, seed + 11))[:, None]
        elif tex in ("grass", "meadow", "foliage"):
            g = fbm(uv, 1.5 if tex != "foliage" else 0.6, 3, seed + 13)
            dry = value_noise(uv, 9.0, seed + 14)[:, None]
            col = base * (0.65 + 0.7 * g)[:, None]
            if tex == "meadow":
                col = col * (1 - 0.6 * dry) + np.array([0.62, 0.55, 0.33]) * 0.6 * dry * (0.7 + 0.5 * g[:, None])
            col = col * (0.85 + 0.3 * value_noise(uv, 0.08, seed + 15))[:, None]
        elif tex == "dirt":
            g = fbm(uv, 0.8, 3, seed + 19)
            rut = 0.85 + 0.15 * np.cos(uv[:, 1] * 3.0 + 1.3 * np.sin(uv[:, 0] * 0.1))
            col = base * ((0.7 + 0.5 * g) * rut)[:, None]
            col = col * (0.85 + 0.3 * value_noise(uv, 0.06, seed + 20))[:, None]
        elif tex == "rock":
            col = base * (0.6 + 0.6 * fbm(p[:, :2] + p[:, 1:], 0.3, 3, seed + 23))[:, None]
        elif tex == "facade":
            col = _facade(base, uv, n, seed)
        elif tex == "car":
            col = np.where((p[:, 2] < 0.45)[:, None], np.array([0.06, 0.06, 0.07]), base)
            col = col * (0.95 + 0.05 * n[:, 2:3])
        elif tex == "cabin":
            side = np.abs(n[:, 2]) < 0.5
            col = np.where(side[:, None], np.array([0.10, 0.12, 0.15]), base)
        elif tex == "bark":
            col = base * (0.7 + 0.5 * value_noise(np.stack([uv[:, 0] * 8, uv[:, 1]], 1), 0.5, seed + 29))[:, None]
        elif tex == "wood":
            grain = 0.94 + 0.06 * np.sin(uv[:, 1] * 30 + 5 * value_noise(uv * np.array([0.3, 1.0]), 0.3, seed + 31))
            plank = 0.9 + 0.2 * value_noise(np.stack([np.floor(uv[:, 0] / 1.2), np.floor(uv[:, 1] / 0.2)], 1), 1.0,
                                            seed + 32)
            col = base * (grain * plank)[:, None]
        else:
            col = np.broadcast_to(base, (sel.size, 3)) * (0.95 + 0.1 * value_noise(uv, 0.5, seed + 37))[:, None]
        out[sel] = col
    return out


def _facade(base: np.ndarray, uv: np.ndarray, n: np.ndarray, seed: int) -> np.ndarray:
    col = base * (0.9 + 0.15 * fbm(uv, 2.0, 2, seed + 41))[:, None]
    a, z = uv[:, 0], uv[:, 1]
    vertical = np.abs(n[:, 2]) < 0.5
    window = vertical & (np.mod(a, 3.0) > 1.0) & (np.mod(a, 3.0) < 2.4) & (np.mod(z, 3.2) > 1.0) & (z > 1.0)
    window &= np.mod(z, 3.2) < 2.6
    glass = np.array([0.16, 0.19, 0.23]) * (0.8 + 0.5 * value_noise(np.floor(uv / 3.0), 1.0, seed + 43))[:, None]
    col = np.where(window[:, None], glass, col)
    plinth = vertical & (z < 0.6)
    col[plinth] *= 0.7
    return col


def sky_colour(dirs: np.ndarray, seed: int, clouds: float = 0.5) -> np.ndarray:
    """(M, 3) sky radiance along world directions (M, 3): horizon-to-zenith gradient and soft clouds."""
    unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    elev = np.clip(unit[:, 2], 0.0, 1.0)
    horizon = np.array([0.80, 0.86, 0.92])
    zenith = np.array([0.33, 0.52, 0.84])
    w = np.sqrt(elev)[:, None]
    col = horizon * (1 - w) + zenith * w
    if clouds > 0:
        az = np.arctan2(unit[:, 1], unit[:, 0])
        proj = np.stack([az * 6.0, 1.0 / (elev + 0.08)], axis=1)
        c = np.clip((fbm(proj, 1.2, 4, seed + 53) - (1 - clouds)) * 2.5, 0, 1)[:, None]
        col = col * (1 - c) + np.array([0.93, 0.93, 0.94]) * c
    return col


def shade(scene: Scene, hits: Hits, origin: np.ndarray, dirs: np.ndarray, width: int, height: int,
          rng: np.random.Generator, *, sun: np.ndarray, haze_m: float = 350.0, clouds: float = 0.5,
          seed: int = 0, lit: np.ndarray | None = None, noise: float = 0.012,
          points: np.ndarray | None = None) -> np.ndarray:
    """Render ``hits`` of camera rays ``dirs`` (H*W, 3) into an (H, W, 3) uint8 RGB image.

    Args:
        sun: (3,) unit world direction towards the sun.
        lit: optional (H*W,) float in [0, 1], 0 where the hit is in shadow.
        points: optional (M, 3) world hit points of the M hit pixels (computed when None).
    """
    n_px = dirs.shape[0]
    rgb = np.empty((n_px, 3), np.float32)
    hit = hits.hit
    idx = np.flatnonzero(hit)
    sky = np.flatnonzero(~hit)
    rgb[sky] = sky_colour(dirs[sky], seed, clouds)
    if idx.size:
        if points is None:
            points = origin + hits.t[idx, None] * dirs[idx]
        alb = albedo(scene, hits, idx, points, seed).astype(np.float32)
        n = hits.normal[idx].astype(np.float32)
        light = np.clip(n @ sun.astype(np.float32), 0.0, None)
        if lit is not None:
            light *= lit[idx].astype(np.float32)
        light = 0.75 * light + 0.42 + 0.16 * n[:, 2]
        alb *= light[:, None]
        alb *= np.array([1.0, 0.98, 0.94], np.float32)
        dist = np.linalg.norm((points - origin).astype(np.float32), axis=1)
        fog = 1.0 - np.exp(dist * np.float32(-1.0 / haze_m))
        alb += fog[:, None] * (np.array([0.78, 0.83, 0.88], np.float32) - alb)
        rgb[idx] = alb
    rgb += noise * rng.standard_normal(rgb.shape, dtype=np.float32)
    np.clip(rgb, 0.0, 1.0, out=rgb)
    code = (rgb * 1023.0 + 0.5).astype(np.int16)
    return _GAMMA_LUT[code].reshape(height, width, 3)


def shadow_mask(scene: Scene, points: np.ndarray, sun: np.ndarray) -> np.ndarray:
    """(M,) float: 1 where ``points`` (M, 3) see the sun, 0 where a bounded primitive blocks it.

    Shadow rays start slightly above each point; every bounded primitive is tested only on the points
    inside the ground footprint of its shadow (its bounding box swept along the sun direction).
    """
    lit = np.ones(points.shape[0])
    horiz = sun[:2] / max(sun[2], 0.05)
    cell = 1.0
    lo_xy = points[:, :2].min(axis=0) if points.size else np.zeros(2)
    cells = np.floor((points[:, :2] - lo_xy) / cell).astype(np.int64)
    shape = cells.max(axis=0) + 1 if points.size else np.ones(2, np.int64)
    bins = Bins(cells[:, 0], cells[:, 1], int(shape[0]), int(shape[1]))
    for obj in scene.objects:
        if obj.kind not in ("box", "cylinder", "ellipsoid"):
            continue
        lo, hi = _aabb(obj)
        reach = hi[2] - min(lo[2], 0.0)
        xlo = np.minimum(lo[:2], lo[:2] - horiz * reach)
        xhi = np.maximum(hi[:2], hi[:2] - horiz * reach)
        (r0, c0), (r1, c1) = np.floor((xlo - lo_xy) / cell).astype(int), np.floor((xhi - lo_xy) / cell).astype(int)
        cand = bins.query(r0, r1, c0, c1)
        cand = cand[(points[cand, 2] < hi[2]) & (lit[cand] > 0)]
        if not cand.size:
            continue
        t = _occlusion(obj, points[cand] + 0.02 * sun, sun)
        lit[cand[np.isfinite(t)]] = 0.0
    return lit


def _aabb(obj) -> tuple[np.ndarray, np.ndarray]:
    p = obj.params
    if obj.kind == "box":
        c, h = (p["lo"] + p["hi"]) / 2, (p["hi"] - p["lo"]) / 2
        r = np.hypot(h[0], h[1]) if p["yaw"] else None
        half = np.array([r, r, h[2]]) if r is not None else h
        return c - half, c + half
    if obj.kind == "cylinder":
        return np.array([*(p["c"] - p["r"]), p["z0"]]), np.array([*(p["c"] + p["r"]), p["z1"]])
    return p["c"] - p["s"], p["c"] + p["s"]


def _occlusion(obj, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """t of the first hit of rays from many ``origins`` (M, 3) along one ``direction`` (inf = none)."""
    return _INTERSECT_MANY[obj.kind](origins, direction, obj)


def _many_box(origins, direction, obj):
    p = obj.params
    lo, hi, yaw = p["lo"], p["hi"], p["yaw"]
    d = np.broadcast_to(direction, origins.shape).copy()
    o = origins
    if yaw:
        c = (lo + hi) / 2
        cs, sn = np.cos(yaw), np.sin(yaw)
        rot = np.array([[cs, sn, 0.0], [-sn, cs, 0.0], [0.0, 0.0, 1.0]])
        o = (o - c) @ rot.T + c
        d = d @ rot.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - o) / d
        t2 = (hi - o) / d
    tn = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf).max(axis=1)
    tf = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(axis=1)
    return np.where((tn <= tf) & (tf > 0), np.maximum(tn, 0.0), np.inf)


def _many_cylinder(origins, direction, obj):
    p = obj.params
    ox, oy = origins[:, 0] - p["c"][0], origins[:, 1] - p["c"][1]
    dx, dy, dz = direction
    a = dx * dx + dy * dy
    b = 2 * (ox * dx + oy * dy)
    c = ox * ox + oy * oy - p["r"] ** 2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b + np.sqrt(disc)) / (2 * a)  # exit: origins inside the infinite cylinder count as hits
        t0 = (-b - np.sqrt(disc)) / (2 * a)
        tz0, tz1 = (p["z0"] - origins[:, 2]) / dz, (p["z1"] - origins[:, 2]) / dz
    lo = np.maximum(np.maximum(t0, np.minimum(tz0, tz1)), 0.0)
    hi = np.minimum(t, np.maximum(tz0, tz1))
    return np.where((disc >= 0) & (lo <= hi), lo, np.inf)


def _many_ellipsoid(origins, direction, obj):
    p = obj.params
    oo = (origins - p["c"]) / p["s"]
    dd = direction / p["s"]
    a = dd @ dd
    b = 2 * oo @ dd
    c = np.einsum("ij,ij->i", oo, oo) - 1.0
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore"):
        t = (-b + np.sqrt(disc)) / (2 * a)
    return np.where((disc >= 0) & (t > 0), t, np.inf)


_INTERSECT_MANY = {"box": _many_box, "cylinder": _many_cylinder, "ellipsoid": _many_ellipsoid}
