"""Constant-curvature motion primitives on the ground plane (ground frame of ``psvnet.planner.camera``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Primitives:
    """A library of arcs that all start at the origin heading ``+z``.

    Attributes:
        curvature: (N,) 1/m, positive turns right (towards ``+x``).
        s: (S,) arc length of the samples, metres.
        points: (N, S, 2) ground (x, z) of the samples, metres.
    """

    curvature: np.ndarray
    s: np.ndarray
    points: np.ndarray

    @property
    def length(self) -> float:
        """Arc length in metres."""
        return float(self.s[-1])

    def end_heading(self) -> np.ndarray:
        """(N,) heading at the end of each arc, radians from ``+z`` towards ``+x``."""
        return self.curvature * self.length


def arc_points(curvature: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Ground points of arcs from the origin heading ``+z``.

    Args:
        curvature: (N,) 1/m (positive = right).
        s: (S,) arc lengths in metres.

    Returns:
        (N, S, 2) (x, z): ``x = (1 - cos(k s)) / k``, ``z = sin(k s) / k`` (the straight line at k = 0).
    """
    k = np.asarray(curvature, np.float64)[:, None]
    s = np.asarray(s, np.float64)[None, :]
    ks = k * s
    small = np.abs(k) < 1e-9
    safe = np.where(small, 1.0, k)
    x = np.where(small, 0.5 * k * s**2, (1.0 - np.cos(ks)) / safe)
    z = np.where(small, s, np.sin(ks) / safe)
    return np.stack([x, z], -1)


def make_primitives(n: int, max_curvature: float, length_m: float, n_samples: int) -> Primitives:
    """``n`` arcs with curvatures ``linspace(-max_curvature, max_curvature, n)`` of length ``length_m``,
    sampled at ``n_samples`` points evenly spaced in arc length (the start point excluded)."""
    curvature = np.linspace(-max_curvature, max_curvature, n) if n > 1 else np.zeros(1)
    s = np.linspace(length_m / n_samples, length_m, n_samples)
    return Primitives(curvature, s, arc_points(curvature, s))


def advance(pose: np.ndarray, curvature: float, distance: float) -> np.ndarray:
    """Pose after driving ``distance`` metres along an arc of ``curvature``.

    Args:
        pose: (3,) world (x, z, heading) with heading in radians from ``+z`` towards ``+x``.

    Returns:
        (3,) the new pose.
    """
    local = arc_points(np.array([curvature]), np.array([distance]))[0, 0]
    return np.concatenate([to_world(pose, local[None])[0], [pose[2] + curvature * distance]])


def to_world(pose: np.ndarray, xz: np.ndarray) -> np.ndarray:
    """Vehicle-frame ground points (..., 2) to world (x, z) for a pose (x, z, heading)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    x, z = xz[..., 0], xz[..., 1]
    return np.stack([pose[0] + c * x + s * z, pose[1] - s * x + c * z], -1)


def to_vehicle(pose: np.ndarray, xz: np.ndarray) -> np.ndarray:
    """World ground points (..., 2) to the vehicle frame of pose (x, z, heading)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx, dz = xz[..., 0] - pose[0], xz[..., 1] - pose[1]
    return np.stack([c * dx - s * dz, s * dx + c * dz], -1)
