"""Scene geometry and a vectorised nearest-hit ray caster (numpy, float64).

World frame: x forward along the road, y left, z up, metres; the ground is near z = 0.
Rays are ``o + t d`` with a common origin ``o`` (3,) and directions ``d`` (N, 3), not necessarily unit:
camera rays use ``d = R^T K^-1 [u, v, 1]`` so that ``t`` is the camera Z-depth directly.

Primitives: lateral ground bands with vertical curb faces (roads, sidewalks), boxes (optionally
rotated about z, or seen from inside for rooms), vertical cylinders with a top cap, ellipsoids and
a bilinear height field (terrain; ray-marched then refined by bisection). Each primitive carries a
material id and an RGB tint. Bounded primitives are culled per ray with a bounding-sphere cone test,
nearest first, so a frame costs little more than its ground.

Longer than 350 lines on purpose: one ray caster; every primitive's intersection updates the same
:class:`Hits` through the same culling, so they are kept beside it.

Length (over ~350 lines): one vectorised intersection routine per primitive, all serving the same
``Scene.cast`` (camera rays, shadow rays and the planner's worlds use this one caster).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

EPS = 1e-6
NO_HIT = -1


@dataclass
class Hits:
    """Nearest hits of N rays.

    Attributes:
        t: (N,) ray parameter of the hit (inf where nothing was hit).
        normal: (N, 3) unit world normal, facing the ray (n . d < 0); 0 where no hit.
        material: (N,) int material id, ``NO_HIT`` where nothing was hit.
        obj: (N,) int object index into ``Scene.objects`` (``NO_HIT`` where nothing was hit).
    """

    t: np.ndarray
    normal: np.ndarray
    material: np.ndarray
    obj: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(N,) bool: the ray hit a surface."""
        return self.material != NO_HIT


@dataclass
class Obj:
    """One primitive: ``kind`` in box, room, cylinder, ellipsoid, bands, heightfield."""

    kind: str
    material: int
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Waves:
    """Smooth bump field ``w(x, y) = sqrt(2 / n) sum_i sin(k_i . (x, y) + phase_i)`` (unit RMS).

    Attributes:
        k: (n, 2) wave vectors, radians per metre; phase: (n,) radians.
    """

    k: np.ndarray
    phase: np.ndarray

    @classmethod
    def random(cls, rng: np.random.Generator, n: int = 8, wavelength_m: tuple[float, float] = (0.25, 0.9)) -> Waves:
        """``n`` waves of random direction and wavelength in ``wavelength_m``."""
        angle = rng.uniform(0.0, np.pi, n)
        k = 2 * np.pi / rng.uniform(*wavelength_m, n)
        return cls(np.stack([k * np.cos(angle), k * np.sin(angle)], 1), rng.uniform(0.0, 2 * np.pi, n))

    def _arg(self, xy: np.ndarray) -> np.ndarray:
        return xy @ self.k.T + self.phase

    @property
    def _scale(self) -> float:
        return float(np.sqrt(2.0 / len(self.phase)))

    @property
    def bound(self) -> float:
        """Largest possible ``|w|`` (all waves at a crest): ``sqrt(2 n)``."""
        return float(np.sqrt(2.0 * len(self.phase)))

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) points -> (N,) heights of unit RMS."""
        return np.sin(self._arg(xy)).sum(1) * self._scale

    def gradient(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) points -> (N, 2) gradient (d/dx, d/dy)."""
        return np.cos(self._arg(xy)) @ self.k * self._scale


@dataclass
class Scene:
    """A list of primitives plus free-form metadata used by shading (lane layout, sun, ...)."""

    objects: list[Obj] = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    def add(self, kind: str, material: int, tint: tuple[float, float, float] = (1.0, 1.0, 1.0), **params) -> int:
        """Append a primitive and return its object index."""
        self.objects.append(Obj(kind, material, tuple(float(c) for c in tint), params))
        return len(self.objects) - 1

    def box(self, lo, hi, material: int, tint=(1.0, 1.0, 1.0), yaw: float = 0.0) -> int:
        """Box with corners ``lo``, ``hi`` (in its own frame), rotated by ``yaw`` about its centre's z axis."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        return self.add("box", material, tint, lo=lo, hi=hi, yaw=float(yaw))

    def room(self, lo, hi, materials: tuple[int, int, int], tint=(1.0, 1.0, 1.0)) -> int:
        """Axis-aligned room seen from inside; ``materials`` = (floor, walls, ceiling)."""
        return self.add("room", materials[1], tint, lo=np.asarray(lo, float), hi=np.asarray(hi, float),
                        floor=materials[0], ceiling=materials[2])

    def cylinder(self, cx: float, cy: float, r: float, z0: float, z1: float, material: int,
                 tint=(1.0, 1.0, 1.0)) -> int:
        """Vertical cylinder of radius ``r`` from ``z0`` to ``z1`` with a top cap."""
        return self.add("cylinder", material, tint, c=np.array([cx, cy]), r=float(r), z0=float(z0), z1=float(z1))

    def ellipsoid(self, centre, radii, material: int, tint=(1.0, 1.0, 1.0)) -> int:
        """Axis-aligned ellipsoid."""
        return self.add("ellipsoid", material, tint, c=np.asarray(centre, float), s=np.asarray(radii, float))

    def bands(self, edges, heights, materials, curb_material: int, tint=(1.0, 1.0, 1.0), roughness=None,
              waves: Waves | None = None) -> int:
        """Ground of lateral bands: band k spans ``edges[k-1] <= y < edges[k]`` at height ``heights[k]``.

        ``len(heights) == len(edges) + 1``; a height step between bands is a vertical curb face.
        ``roughness[k]`` (metres, default 0 = flat) makes band k the bumpy surface
        ``heights[k] + roughness[k] * waves(x, y)`` (grass, rough verges); ``waves`` is required then.
        """
        edges = np.asarray(edges, float)
        heights = np.asarray(heights, float)
        if heights.shape != (edges.size + 1,) or np.any(np.diff(edges) <= 0):
            raise ValueError(f"bands: need increasing edges (K-1,) and heights (K,), got {edges}, {heights}")
        rough = np.zeros_like(heights) if roughness is None else np.asarray(roughness, float)
        if rough.shape != heights.shape or np.any(rough < 0) or (np.any(rough > 0) and waves is None):
            raise ValueError(f"bands: need roughness (K,) >= 0 and waves for rough bands, got {roughness}")
        return self.add("bands", curb_material, tint, edges=edges, heights=heights,
                        materials=np.asarray(materials, int), roughness=rough, waves=waves)

    def heightfield(self, x0: float, y0: float, spacing: float, z: np.ndarray, material: int,
                    t_max: float = 150.0, track: tuple | None = None, track_material: int = 0) -> int:
        """Terrain ``z[iy, ix]`` at ``(x0 + ix spacing, y0 + iy spacing)``, bilinear, clamped outside.

        ``track`` = (amplitudes, wavenumbers, phases, offset, half_width): hits with
        ``|y - track_centre(x)| < half_width`` get ``track_material`` (see ``track_centre``).
        """
        z = np.asarray(z, float)
        return self.add("heightfield", material, (1.0, 1.0, 1.0), x0=float(x0), y0=float(y0), s=float(spacing),
                        z=z, zmax=float(z.max()), t_max=float(t_max), track=track, track_material=track_material,
                        zflat=z.ravel(), lipschitz=float(np.hypot(*np.gradient(z, spacing)).max() * 1.5 + 0.05))

    def cast(self, origin: np.ndarray, dirs: np.ndarray, t_max: float = np.inf) -> Hits:
        """Nearest hit of rays ``origin + t dirs`` (t > 0) against every primitive.

        Args:
            origin: (3,) common ray origin, metres.
            dirs: (N, 3) directions (any length; ``t`` is in units of ``|dirs|``).
            t_max: hits beyond this ``t`` are ignored.
        """
        origin = np.asarray(origin, float)
        dirs = np.asarray(dirs, float)
        if origin.shape != (3,) or dirs.ndim != 2 or dirs.shape[1] != 3:
            raise ValueError(f"cast: expected origin (3,) and dirs (N, 3), got {origin.shape} and {dirs.shape}")
        n = dirs.shape[0]
        hits = Hits(np.full(n, float(t_max)), np.zeros((n, 3)), np.full(n, NO_HIT, np.int32),
                    np.full(n, NO_HIT, np.int32))
        length = np.linalg.norm(dirs, axis=1)
        unit = dirs / length[:, None]
        # Unbounded primitives first (they occlude most rays), then bounded ones nearest first, each
        # tested only on the rays of its direction bins, then culled by its bounding cone.
        for i, obj in enumerate(self.objects):
            if obj.kind in ("bands", "room"):
                _update(hits, np.arange(n), *_INTERSECT[obj.kind](origin, dirs, obj), i, obj)
        bounded = []
        for i, obj in enumerate(self.objects):
            if obj.kind in ("box", "cylinder", "ellipsoid"):
                centre, radius = _bounding_sphere(obj)
                bounded.append((max(np.linalg.norm(centre - origin) - radius, 0.0), i, centre, radius))
        if bounded:
            bins = DirectionBins(unit)
        with np.errstate(invalid="ignore"):
            for near, i, centre, radius in sorted(bounded, key=lambda item: item[0]):
                obj = self.objects[i]
                v = centre - origin
                dist = np.linalg.norm(v)
                if dist > radius:
                    idx = bins.cone(v / dist, float(np.arcsin(radius / dist)))
                    idx = idx[unit[idx] @ (v / dist) >= np.sqrt(1.0 - (radius / dist) ** 2)]
                else:
                    idx = np.arange(n)
                idx = idx[hits.t[idx] * length[idx] > near]
                if idx.size:
                    _update(hits, idx, *_INTERSECT[obj.kind](origin, dirs[idx], obj), i, obj)
        for i, obj in enumerate(self.objects):
            if obj.kind == "heightfield":
                _heightfield(hits, origin, dirs, length, obj, i)
            elif obj.kind == "bands":
                _rough_bands(hits, origin, dirs, obj, i)
        hits.t[~hits.hit] = np.inf
        return hits


class Bins:
    """Points sorted into a 2-D grid of integer cells, for fast range queries.

    Args:
        row: (N,) int row cell of each point; col: (N,) int column cell; ncols: number of columns.
    """

    def __init__(self, row: np.ndarray, col: np.ndarray, nrows: int, ncols: int) -> None:
        self.nrows, self.ncols = nrows, ncols
        key = np.clip(row, 0, nrows - 1) * ncols + np.clip(col, 0, ncols - 1)
        self.order = np.argsort(key, kind="stable")
        self.starts = np.searchsorted(key[self.order], np.arange(nrows * ncols + 1))

    def query(self, r0: int, r1: int, c0: int, c1: int, wrap: bool = False) -> np.ndarray:
        """Indices of the points in rows ``r0..r1`` and columns ``c0..c1`` (inclusive; columns wrap)."""
        r0, r1 = max(r0, 0), min(r1, self.nrows - 1)
        spans = []
        if wrap and c1 - c0 + 1 >= self.ncols:
            c0, c1 = 0, self.ncols - 1
        for r in range(r0, r1 + 1):
            if wrap and (c0 < 0 or c1 >= self.ncols):
                pieces = [(c0 % self.ncols, self.ncols - 1), (0, c1 % self.ncols)]
            else:
                pieces = [(max(c0, 0), min(c1, self.ncols - 1))]
            for a, b in pieces:
                if a <= b:
                    spans.append(self.order[self.starts[r * self.ncols + a]:self.starts[r * self.ncols + b + 1]])
        return np.concatenate(spans) if spans else np.zeros(0, np.int64)


class DirectionBins(Bins):
    """Unit directions (N, 3) binned by elevation and azimuth (``step_deg`` cells)."""

    def __init__(self, unit: np.ndarray, step_deg: float = 0.5) -> None:
        self.step = np.deg2rad(step_deg)
        el = np.arcsin(np.clip(unit[:, 2], -1.0, 1.0))
        az = np.arctan2(unit[:, 1], unit[:, 0])
        nrows, ncols = int(np.ceil(np.pi / self.step)), int(np.ceil(2 * np.pi / self.step))
        super().__init__(((el + np.pi / 2) / self.step).astype(np.int64), ((az + np.pi) / self.step).astype(np.int64),
                         nrows, ncols)

    def cone(self, axis: np.ndarray, half_angle: float) -> np.ndarray:
        """Candidate indices of the directions within ``half_angle`` (rad) of the unit ``axis`` (superset)."""
        el = float(np.arcsin(np.clip(axis[2], -1.0, 1.0)))
        az = float(np.arctan2(axis[1], axis[0]))
        a = half_angle + self.step
        if abs(el) + a > np.deg2rad(80.0):
            c0, c1 = 0, self.ncols - 1
        else:
            da = np.arcsin(min(1.0, np.sin(a) / np.cos(abs(el) + a)))
            c0, c1 = int(np.floor((az - da + np.pi) / self.step)), int(np.floor((az + da + np.pi) / self.step))
        r0, r1 = int(np.floor((el - a + np.pi / 2) / self.step)), int(np.floor((el + a + np.pi / 2) / self.step))
        return self.query(r0, r1, c0, c1, wrap=True)


def _update(hits: Hits, idx: np.ndarray, t: np.ndarray, normal: np.ndarray, material, obj_index: int,
            obj: Obj) -> None:
    """Keep the new hits (t, normal, material) of rays ``idx`` that are nearer than the current ones."""
    better = t < hits.t[idx]
    sel = idx[better]
    hits.t[sel] = t[better]
    hits.normal[sel] = normal[better]
    hits.material[sel] = material[better] if isinstance(material, np.ndarray) else material
    hits.obj[sel] = obj_index


def _bounding_sphere(obj: Obj) -> tuple[np.ndarray, float]:
    p = obj.params
    if obj.kind == "box":
        return (p["lo"] + p["hi"]) / 2, float(np.linalg.norm(p["hi"] - p["lo"]) / 2)
    if obj.kind == "cylinder":
        half = (p["z1"] - p["z0"]) / 2
        return np.array([p["c"][0], p["c"][1], p["z0"] + half]), float(np.hypot(half, p["r"]))
    return p["c"], float(p["s"].max())


def _box(o: np.ndarray, d: np.ndarray, obj: Obj):
    p = obj.params
    lo, hi, yaw = p["lo"], p["hi"], p["yaw"]
    if yaw:
        c = (lo + hi) / 2
        cs, sn = np.cos(yaw), np.sin(yaw)
        rot = np.array([[cs, sn, 0.0], [-sn, cs, 0.0], [0.0, 0.0, 1.0]])  # world -> box frame
        o = rot @ (o - c) + c
        d = d @ rot.T
    near, far, axis = None, None, None
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):  # slab test one axis at a time (1-D arrays are faster than axis reductions)
            inv = 1.0 / d[:, k]
            t1 = (lo[k] - o[k]) * inv
            t2 = (hi[k] - o[k]) * inv
            tn, tf = np.fmin(t1, t2), np.fmax(t1, t2)  # fmin/fmax drop the NaN of 0 * inf
            if near is None:
                near, far, axis = tn, tf, np.zeros(tn.shape, np.int8)
            else:
                axis = np.where(tn > near, np.int8(k), axis)
                near, far = np.fmax(near, tn), np.fmin(far, tf)
    ok = (near <= far) & (near > EPS)
    t = np.where(ok, near, np.inf)
    normal = np.zeros_like(d)
    rows = np.arange(d.shape[0])
    normal[rows, axis] = -np.sign(d[rows, axis])
    if yaw:
        normal = normal @ rot
    return t, normal, obj.material


def _room(o: np.ndarray, d: np.ndarray, obj: Obj):
    p = obj.params
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        tfar = np.maximum((p["lo"] - o) * inv, (p["hi"] - o) * inv)
    tfar = np.where(np.isnan(tfar), np.inf, tfar)
    axis = np.argmin(tfar, axis=1)
    rows = np.arange(d.shape[0])
    t = tfar[rows, axis]
    normal = np.zeros_like(d)
    normal[rows, axis] = -np.sign(d[rows, axis])
    material = np.full(d.shape[0], obj.material, np.int32)
    vertical = axis == 2
    material[vertical & (d[:, 2] < 0)] = p["floor"]
    material[vertical & (d[:, 2] > 0)] = p["ceiling"]
    return t, normal, material


def _cylinder(o: np.ndarray, d: np.ndarray, obj: Obj):
    p = obj.params
    ox, oy = o[0] - p["c"][0], o[1] - p["c"][1]
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    a = dx * dx + dy * dy
    b = 2 * (ox * dx + oy * dy)
    c = ox * ox + oy * oy - p["r"] ** 2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        ts = (-b - np.sqrt(disc)) / (2 * a)
        z = o[2] + ts * dz
        side = (disc >= 0) & (ts > EPS) & (z >= p["z0"]) & (z <= p["z1"])
        ts = np.where(side, ts, np.inf)
        tc = (p["z1"] - o[2]) / dz
    cx, cy = ox + tc * dx, oy + tc * dy
    cap = (tc > EPS) & (cx * cx + cy * cy <= p["r"] ** 2)
    tc = np.where(cap, tc, np.inf)
    use_cap = tc < ts
    t = np.minimum(ts, tc)
    normal = np.zeros_like(d)
    with np.errstate(invalid="ignore"):
        normal[:, 0] = np.where(use_cap, 0.0, (ox + ts * dx) / p["r"])
        normal[:, 1] = np.where(use_cap, 0.0, (oy + ts * dy) / p["r"])
    normal[:, 2] = np.where(use_cap, 1.0, 0.0)
    normal[~np.isfinite(t)] = 0.0
    return t, normal, obj.material


def _ellipsoid(o: np.ndarray, d: np.ndarray, obj: Obj):
    p = obj.params
    c, s = p["c"], p["s"]
    oo = (o - c) / s
    dd = d / s
    a = np.einsum("ij,ij->i", dd, dd)
    b = 2 * dd @ oo
    cc = oo @ oo - 1.0
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    ok = (disc >= 0) & (t > EPS)
    t = np.where(ok, t, np.inf)
    pt = o + np.where(ok, t, 0.0)[:, None] * d
    normal = (pt - c) / s**2
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    return t, normal, obj.material


def _bands(o: np.ndarray, d: np.ndarray, obj: Obj):
    p = obj.params
    edges, heights, materials, rough = p["edges"], p["heights"], p["materials"], p["roughness"]
    n = d.shape[0]
    best = np.full(n, np.inf)
    normal = np.zeros((n, 3))
    material = np.full(n, NO_HIT, np.int32)
    dz = d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        for h in np.unique(heights):
            t = (h - o[2]) / dz
            band = np.searchsorted(edges, o[1] + t * d[:, 1], side="right")
            ok = (t > EPS) & (heights[band] == h) & (rough[band] == 0) & (t < best)
            best = np.where(ok, t, best)
            material = np.where(ok, materials[band], material)
            normal[ok] = (0.0, 0.0, 1.0)
        for k, e in enumerate(edges):
            h0, h1 = heights[k], heights[k + 1]
            if h0 == h1:
                continue
            t = (e - o[1]) / d[:, 1]
            z = o[2] + t * dz
            ok = (t > EPS) & (z >= min(h0, h1)) & (z <= max(h0, h1)) & (t < best)
            best = np.where(ok, t, best)
            material = np.where(ok, obj.material, material)
            normal[ok] = 0.0
            normal[ok, 1] = -np.sign(d[ok, 1])
    return best, normal, material


ROUGH_STEP_M = 0.08  # horizontal march step between those planes (bump wavelengths >= 0.25 m), then bisection
ROUGH_MAX_STEPS = 24  # cap for grazing rays (far ground, coarser there)


def _bisect(lo: np.ndarray, hi: np.ndarray, above: Callable[[np.ndarray], np.ndarray], iterations: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """Narrow per-ray brackets ``[lo, hi]`` of a surface crossing (``above(lo)`` true, ``above(hi)``
    false) by halving ``iterations`` times; returns the final ``(lo, hi)``."""
    for _ in range(iterations):
        mid = (lo + hi) / 2
        up = above(mid)
        lo = np.where(up, mid, lo)
        hi = np.where(up, hi, mid)
    return lo, hi


def _rough_bands(hits: Hits, o: np.ndarray, d: np.ndarray, obj: Obj, index: int) -> None:
    """The bumpy bands of a ``bands`` object (its flat bands and curbs are in ``_bands``); run after
    every other primitive so that rays already stopped nearer are not marched."""
    p = obj.params
    edges = p["edges"]
    for k in np.flatnonzero(p["roughness"] > 0):
        y_range = (edges[k - 1] if k > 0 else -np.inf, edges[k] if k < edges.size else np.inf)
        idx, t, normal = _rough_band(o, d, y_range, p["heights"][k], p["roughness"][k], p["waves"], hits.t)
        _update(hits, idx, t, normal, p["materials"][k], index, obj)


def _rough_band(o: np.ndarray, d: np.ndarray, y_range: tuple[float, float], h: float, amplitude: float,
                waves: Waves, best: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hits of descending rays on the bumpy band ``h + amplitude * waves(x, y)`` for ``y`` in ``y_range``.

    The surface lies between the planes ``h +- waves.bound * amplitude``; each ray is sampled every
    ``ROUGH_STEP_M`` of horizontal travel between its two crossings (points outside the band count as
    above the surface), and the first sample below the surface is refined by bisection.

    Returns:
        ray indices, their ``t`` (each <= ``best``, the (all rays,) current nearest hits) and (N, 3)
        unit normals.
    """
    top, bottom = h + waves.bound * amplitude, h - waves.bound * amplitude
    cand = np.flatnonzero((d[:, 2] < 0) & (o[2] > top))
    dd = d[cand]
    t0 = (top - o[2]) / dd[:, 2]
    t1 = np.minimum((bottom - o[2]) / dd[:, 2], best[cand])
    y0, y1 = o[1] + t0 * dd[:, 1], o[1] + t1 * dd[:, 1]
    keep = (t1 > t0) & (np.maximum(y0, y1) >= y_range[0]) & (np.minimum(y0, y1) < y_range[1])
    cand, dd, t0, t1 = cand[keep], dd[keep], t0[keep], t1[keep]
    steps = np.clip(np.ceil((t1 - t0) * np.hypot(dd[:, 0], dd[:, 1]) / ROUGH_STEP_M), 1, ROUGH_MAX_STEPS).astype(int)
    dt = (t1 - t0) / steps

    def below(t: np.ndarray, rays: np.ndarray) -> np.ndarray:
        p = o + t[:, None] * dd[rays]
        inside = (p[:, 1] >= y_range[0]) & (p[:, 1] < y_range[1])
        surface = h + amplitude * waves(p[:, :2])
        return inside & (p[:, 2] <= surface)

    hi = np.full(cand.size, np.nan)
    rays = np.arange(cand.size)
    for i in range(1, int(steps.max(initial=0)) + 1):
        rays = rays[steps[rays] >= i]
        if rays.size == 0:
            break
        t = t0[rays] + dt[rays] * i
        hit = below(t, rays)
        hi[rays[hit]] = t[hit]
        rays = rays[~hit]
    rays = np.flatnonzero(~np.isnan(hi))
    _, t = _bisect(hi[rays] - dt[rays], hi[rays], lambda mid: ~below(mid, rays), 12)
    p = o + t[:, None] * dd[rays]
    g = waves.gradient(p[:, :2]) * amplitude
    nrm = np.stack([-g[:, 0], -g[:, 1], np.ones(rays.size)], 1)
    return cand[rays], t, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def _heightfield(hits: Hits, o: np.ndarray, d: np.ndarray, length: np.ndarray, obj: Obj, index: int) -> None:
    """Ray-march the height field, then refine the crossing by bisection.

    Steps are Lipschitz-safe (``f / (L |d_xy| - d_z)`` with ``f`` the height above the terrain and
    ``L`` the largest terrain slope) but at least 1 % of the distance; a ray that climbs faster than
    any slope, or leaves ``t_max``, stops.
    """
    p = obj.params
    t_max = np.minimum(hits.t, p["t_max"] / length)
    lip = p["lipschitz"]
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = np.where(d[:, 2] < 0, (o[2] - p["zmax"]) / -d[:, 2], 0.0)
    t0 = np.maximum(t0, 0.05 / length)
    dxy = np.hypot(d[:, 0], d[:, 1])
    rate = lip * dxy - d[:, 2]  # fastest approach of the ray to the terrain per unit t
    active = np.flatnonzero((t0 < t_max) & ~((d[:, 2] >= 0) & (o[2] > p["zmax"])))
    t_prev = t0[active]
    f_prev = o[2] + t_prev * d[active, 2] - height(obj, o[:2] + t_prev[:, None] * d[active, :2])
    keep = f_prev > 0
    active, t_prev, f_prev = active[keep], t_prev[keep], f_prev[keep]
    found_idx, found_lo, found_hi = [], [], []
    while active.size:
        r = rate[active]
        with np.errstate(divide="ignore"):
            safe = np.where(r > 0, f_prev / r, np.inf)
        t = t_prev + np.maximum(safe, 0.02 * t_prev + 0.02 / length[active])
        dd = d[active]
        f = o[2] + t * dd[:, 2] - height(obj, o[:2] + t[:, None] * dd[:, :2])
        crossed = f <= 0
        found_idx.append(active[crossed])
        found_lo.append(t_prev[crossed])
        found_hi.append(t[crossed])
        keep = ~crossed & (t < t_max[active]) & (r > 0)
        active, t_prev, f_prev = active[keep], t[keep], f[keep]
    if not found_idx:
        return
    idx = np.concatenate(found_idx)
    lo = np.concatenate(found_lo)
    hi = np.concatenate(found_hi)
    dd = d[idx]
    lo, hi = _bisect(lo, hi, lambda mid: o[2] + mid * dd[:, 2] - height(obj, o[:2] + mid[:, None] * dd[:, :2]) > 0,
                     14)
    t = (lo + hi) / 2
    gx, gy = height_gradient(obj, o[:2] + t[:, None] * dd[:, :2])
    normal = np.stack([-gx, -gy, np.ones_like(gx)], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    material = np.full(idx.size, obj.material, np.int32)
    if p["track"] is not None:
        pts = o + t[:, None] * dd
        on_track = np.abs(pts[:, 1] - track_centre(p["track"], pts[:, 0])) < p["track"][4]
        material[on_track] = p["track_material"]
    _update(hits, idx, np.where(t < hits.t[idx], t, np.inf), normal, material, index, obj)


def track_centre(track: tuple, x: np.ndarray) -> np.ndarray:
    """Lateral centre ``offset + sum_k a_k sin(w_k x + phi_k)`` of a terrain track at ``x`` (metres)."""
    amps, waves, phases, offset = track[:4]
    y = np.full(np.shape(x), float(offset))
    for a, w, ph in zip(amps, waves, phases, strict=True):
        y = y + a * np.sin(w * np.asarray(x) + ph)
    return y


def _cell(obj: Obj, xy: np.ndarray):
    p = obj.params
    z = p["z"]
    ny, nx = z.shape
    fx = np.clip((xy[:, 0] - p["x0"]) * (1.0 / p["s"]), 0.0, nx - 1.0)
    fy = np.clip((xy[:, 1] - p["y0"]) * (1.0 / p["s"]), 0.0, ny - 1.0)
    ix = np.minimum(fx.astype(np.int64), nx - 2)
    iy = np.minimum(fy.astype(np.int64), ny - 2)
    return z, ix, iy, fx - ix, fy - iy


def height(obj: Obj, xy: np.ndarray) -> np.ndarray:
    """Bilinear terrain height (M,) at points ``xy`` (M, 2) of a heightfield object."""
    z, ix, iy, ax, ay = _cell(obj, xy)
    flat = obj.params["zflat"]
    k = iy * z.shape[1] + ix
    z00, z01 = flat.take(k), flat.take(k + 1)
    z10, z11 = flat.take(k + z.shape[1]), flat.take(k + z.shape[1] + 1)
    top = z00 + ax * (z01 - z00)
    return top + ay * (z10 + ax * (z11 - z10) - top)


def height_gradient(obj: Obj, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact gradient (dz/dx, dz/dy) of the bilinear terrain at ``xy`` (M, 2) (0 outside the grid)."""
    p = obj.params
    z, ix, iy, ax, ay = _cell(obj, xy)
    z00, z01 = z[iy, ix], z[iy, ix + 1]
    z10, z11 = z[iy + 1, ix], z[iy + 1, ix + 1]
    gx = ((1 - ay) * (z01 - z00) + ay * (z11 - z10)) / p["s"]
    gy = ((1 - ax) * (z10 - z00) + ax * (z11 - z01)) / p["s"]
    ny, nx = z.shape
    inside_x = (xy[:, 0] > p["x0"]) & (xy[:, 0] < p["x0"] + (nx - 1) * p["s"])
    inside_y = (xy[:, 1] > p["y0"]) & (xy[:, 1] < p["y0"] + (ny - 1) * p["s"])
    return np.where(inside_x, gx, 0.0), np.where(inside_y, gy, 0.0)


_INTERSECT = {"box": _box, "room": _room, "cylinder": _cylinder, "ellipsoid": _ellipsoid, "bands": _bands}
