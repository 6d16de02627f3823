"""Sensors of the generator: pinhole cameras and a spinning multi-beam LiDAR, as rigid poses in the
world frame (x forward, y left, z up; see ``raycast``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psvdata.synth.raycast import Hits, Scene

# Camera axes (x right, y down, z forward) expressed in a body frame with x forward, y left, z up.
CAM_FROM_BODY = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def rot_x(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about x."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about y."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def body_attitude(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """World-from-body rotation of a vehicle (x forward, y left, z up); positive pitch = nose down."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


@dataclass(frozen=True)
class Pinhole:
    """A pinhole camera: intrinsics ``K`` (3, 3), size, and pose ``X_cam = R X_world + t``."""

    K: np.ndarray
    width: int
    height: int
    R: np.ndarray
    t: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        """(3,) optical centre in the world frame."""
        return -self.R.T @ self.t

    def rays(self) -> np.ndarray:
        """(H*W, 3) world directions ``R^T K^-1 [u, v, 1]`` of the pixel centres, row-major (t = Z-depth)."""
        u, v = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
        pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
        return pix @ (self.R.T @ np.linalg.inv(self.K)).T

    def render(self, scene: Scene) -> Hits:
        """Cast every pixel's ray into ``scene``."""
        return scene.cast(self.centre, self.rays())

    def to_camera(self, vectors: np.ndarray) -> np.ndarray:
        """(N, 3) world vectors -> camera axes (rotation only)."""
        return vectors @ self.R.T


def scaled_K(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """Intrinsics of an image resized by (sx, sy), pixel centres at integer coordinates."""
    K = np.array(K, float)
    K[0, 0] *= sx
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 1] *= sy
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return K


@dataclass(frozen=True)
class SpinningLidar:
    """A spinning LiDAR: ``beams`` elevations evenly spaced from ``elev_max`` to ``elev_min`` (degrees),
    ``360 / az_step`` azimuths; Gaussian range noise ``sigma`` (m), dropout probability, range limits."""

    beams: int = 64
    elev_max_deg: float = 2.0
    elev_min_deg: float = -24.9
    az_step_deg: float = 0.17
    sigma_m: float = 0.02
    dropout: float = 0.08
    min_range_m: float = 1.0
    max_range_m: float = 120.0

    def directions(self) -> tuple[np.ndarray, np.ndarray]:
        """(B*A, 3) unit directions in the sensor frame (x forward, y left, z up) and (B*A,) beam index."""
        elev = np.deg2rad(np.linspace(self.elev_max_deg, self.elev_min_deg, self.beams))
        az = np.deg2rad(np.arange(0.0, 360.0, self.az_step_deg))
        e, a = np.meshgrid(elev, az, indexing="ij")
        d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
        ring = np.repeat(np.arange(self.beams), az.size)
        return d, ring

    def scan(self, scene: Scene, R_world_sensor: np.ndarray, position: np.ndarray, rng: np.random.Generator,
             reflectance) -> tuple[np.ndarray, np.ndarray]:
        """Simulate one revolution.

        Args:
            R_world_sensor: (3, 3) world-from-sensor rotation; ``position`` (3,) sensor origin in the world.
            reflectance: callable(hits, points_world, dirs_world) -> (M,) reflectance in [0, 1] of the hits.

        Returns:
            points (M, 4) float32 (x, y, z in the sensor frame, reflectance) and ring (M,) beam indices.
        """
        d_sensor, ring = self.directions()
        d_world = d_sensor @ R_world_sensor.T
        hits = scene.cast(position, d_world, t_max=self.max_range_m)
        keep = hits.hit & (hits.t >= self.min_range_m) & (rng.random(hits.t.size) >= self.dropout)
        idx = np.flatnonzero(keep)
        sub = Hits(hits.t[idx], hits.normal[idx], hits.material[idx], hits.obj[idx])
        refl = reflectance(sub, position + sub.t[:, None] * d_world[idx], d_world[idx])
        r = sub.t + rng.normal(0.0, self.sigma_m, idx.size)
        xyz = d_sensor[idx] * r[:, None]
        points = np.concatenate([xyz, refl[:, None]], axis=1).astype(np.float32)
        return points, ring[idx]
