"""The planner's camera: a pinhole camera above a flat ground plane, as a ground-to-image homography.

Ground frame G (the vehicle frame of the planner): origin on the ground plane directly below the
camera centre, ``x`` right, ``y`` down (the plane is ``y = 0``), ``z`` forward (the optical axis
projected onto the plane); metres. Headings are measured from ``+z`` towards ``+x`` (positive = right).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from psvdata.errors import DataError


@dataclass(frozen=True)
class GroundCamera:
    """A camera over the ground plane.

    Attributes:
        P: (3, 4) float64 projection of homogeneous ground-frame points (x, y, z, 1) to pixels.
        height: image rows H the projection refers to.
        width: image columns W.
    """

    P: np.ndarray
    height: int
    width: int

    def __post_init__(self) -> None:
        if np.shape(self.P) != (3, 4):
            raise ValueError(f"GroundCamera.P: expected shape (3, 4), got {np.shape(self.P)}")

    @property
    def homography(self) -> np.ndarray:
        """(3, 3) ground (x, z, 1) -> homogeneous pixel (u, v, w)."""
        return self.P[:, [0, 2, 3]]

    @classmethod
    def from_height_pitch(cls, K: np.ndarray, camera_height_m: float, pitch_rad: float, size: tuple[int, int],
                          ) -> GroundCamera:
        """Pinhole camera ``camera_height_m`` above the ground, pitched down by ``pitch_rad`` (no roll).

        Args:
            K: (3, 3) intrinsics (fx, fy, cx, cy) in pixels at ``size``.
            camera_height_m: height of the optical centre above the ground (> 0), metres.
            pitch_rad: angle of the optical axis below the horizon, radians (positive = looking down).
            size: image (H, W) in pixels.
        """
        K = _check_K(K)
        if not camera_height_m > 0:
            raise ValueError(f"camera height must be > 0 m, got {camera_height_m}")
        c, s = np.cos(pitch_rad), np.sin(pitch_rad)
        R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])  # rows: camera axes in G
        centre = np.array([0.0, -camera_height_m, 0.0])
        return cls(K @ np.hstack([R, (-R @ centre)[:, None]]), int(size[0]), int(size[1]))

    @classmethod
    def from_road_calib(cls, P2: np.ndarray, Tr_cam_to_road: np.ndarray, size: tuple[int, int],
                        R0_rect: np.ndarray | None = None) -> GroundCamera:
        """KITTI road camera: image = ``P2 · R0_rect · inv(Tr_cam_to_road)`` · road point.

        KITTI's road frame has the camera axes' orientation (y down, road plane ``y = 0``); the ground
        frame G is re-centred below image_2's optical centre and turned to the horizontal heading of its
        principal axis.

        Args:
            P2: (3, 4) projection of rectified camera coordinates into image_2.
            Tr_cam_to_road: (3, 4) or (4, 4) rigid transform rectified camera -> road.
            size: image (H, W) in pixels.
            R0_rect: (3, 3) rectifying rotation, identity when None.
        """
        P2 = np.asarray(P2, np.float64)
        if P2.shape != (3, 4):
            raise ValueError(f"P2: expected shape (3, 4), got {P2.shape}")
        T = _rigid4(Tr_cam_to_road, "Tr_cam_to_road")
        R0 = np.eye(4)
        if R0_rect is not None:
            R0[:3, :3] = np.asarray(R0_rect, np.float64).reshape(3, 3)
        centre_rect = -np.linalg.solve(P2[:, :3], P2[:, 3])  # image_2's optical centre, rectified coordinates
        to_road = T @ np.linalg.inv(R0)  # rectified coordinates -> road
        centre = (to_road @ np.append(centre_rect, 1.0))[:3]
        axis = to_road[:3, :3] @ P2[2, :3]  # principal axis (third row of P2's left 3x3)
        forward = np.array([axis[0], 0.0, axis[2]])
        forward /= np.linalg.norm(forward)
        right = np.array([forward[2], 0.0, -forward[0]])
        G_to_road = np.eye(4)
        G_to_road[:3, 0], G_to_road[:3, 1], G_to_road[:3, 2] = right, (0.0, 1.0, 0.0), forward
        G_to_road[:3, 3] = (centre[0], 0.0, centre[2])
        return cls(P2 @ R0 @ np.linalg.inv(T) @ G_to_road, int(size[0]), int(size[1]))

    @classmethod
    def from_calib(cls, calib: dict[str, Any], size: tuple[int, int], *, default_height_m: float | None = None,
                   default_pitch_rad: float = 0.0, source: str | Path = "calib") -> GroundCamera:
        """Camera from a prepared calib dict (``psvdata.layout``): ``P2`` + ``Tr_cam_to_road`` when both
        are present, else ``K`` with ``camera_height_m`` / ``camera_pitch_rad`` (or the defaults).

        Raises:
            DataError: no ``K`` / ``P2``, or no camera height anywhere.
        """
        if "P2" in calib and "Tr_cam_to_road" in calib:
            return cls.from_road_calib(np.asarray(calib["P2"]).reshape(3, 4), np.asarray(calib["Tr_cam_to_road"]),
                                       size, None if "R0_rect" not in calib else np.asarray(calib["R0_rect"]))
        if "K" in calib:
            K = np.asarray(calib["K"], np.float64).reshape(3, 3)
        elif "P2" in calib:
            K = np.asarray(calib["P2"], np.float64).reshape(3, 4)[:, :3]
        else:
            raise DataError(source, "calibration with 'K' or 'P2'", f"keys {sorted(calib)}")
        height = calib.get("camera_height_m", default_height_m)
        if height is None:
            raise DataError(source, "'Tr_cam_to_road' or 'camera_height_m' to place the camera over the ground",
                            f"keys {sorted(calib)}", "pass the camera height in the planner config")
        pitch = float(calib.get("camera_pitch_rad", default_pitch_rad))
        return cls.from_height_pitch(K, float(height), pitch, size)

    def resized(self, size: tuple[int, int]) -> GroundCamera:
        """The same camera for the image resized (whole image, no crop) to ``size`` = (H, W)."""
        sy, sx = size[0] / self.height, size[1] / self.width
        S = np.diag([sx, sy, 1.0])
        # pixel centres at integer coordinates: u' = (u + 0.5) * s - 0.5
        S[0, 2], S[1, 2] = 0.5 * sx - 0.5, 0.5 * sy - 0.5
        return GroundCamera(S @ self.P, int(size[0]), int(size[1]))

    def project(self, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project ground points.

        Args:
            xz: (..., 2) ground-frame (x, z) in metres.

        Returns:
            uv: (..., 2) float64 pixel coordinates (u column, v row; pixel centres at integers).
            in_front: (...,) bool, the point lies in front of the camera (positive depth).
        """
        xz = np.asarray(xz, np.float64)
        if xz.shape[-1] != 2:
            raise ValueError(f"project: expected (..., 2) ground points, got shape {xz.shape}")
        Hm = self.homography
        w = Hm[2, 0] * xz[..., 0] + Hm[2, 1] * xz[..., 1] + Hm[2, 2]
        safe = np.where(np.abs(w) > 1e-12, w, 1e-12)
        u = (Hm[0, 0] * xz[..., 0] + Hm[0, 1] * xz[..., 1] + Hm[0, 2]) / safe
        v = (Hm[1, 0] * xz[..., 0] + Hm[1, 1] * xz[..., 1] + Hm[1, 2]) / safe
        return np.stack([u, v], -1), w > 1e-12

    def backproject(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ground point seen at each pixel.

        Args:
            uv: (..., 2) pixel coordinates.

        Returns:
            xz: (..., 2) ground (x, z) in metres (meaningless where not ``on_ground``).
            on_ground: (...,) bool, the pixel's ray hits the ground in front of the camera (below the horizon).
        """
        uv = np.asarray(uv, np.float64)
        if uv.shape[-1] != 2:
            raise ValueError(f"backproject: expected (..., 2) pixels, got shape {uv.shape}")
        Hi = np.linalg.inv(self.homography)
        Hi = Hi / Hi[2, 2] if abs(Hi[2, 2]) > 1e-12 else Hi
        x = Hi[0, 0] * uv[..., 0] + Hi[0, 1] * uv[..., 1] + Hi[0, 2]
        z = Hi[1, 0] * uv[..., 0] + Hi[1, 1] * uv[..., 1] + Hi[1, 2]
        w = Hi[2, 0] * uv[..., 0] + Hi[2, 1] * uv[..., 1] + Hi[2, 2]
        safe = np.where(np.abs(w) > 1e-12, w, 1e-12)
        xz = np.stack([x / safe, z / safe], -1)
        _, in_front = self.project(xz)
        return xz, in_front & (np.abs(w) > 1e-12)


def _check_K(K: np.ndarray) -> np.ndarray:
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K: expected shape (3, 3), got {K.shape}")
    return K


def _rigid4(T: np.ndarray, name: str) -> np.ndarray:
    T = np.asarray(T, np.float64)
    if T.shape == (3, 4):
        T = np.vstack([T, [0.0, 0.0, 0.0, 1.0]])
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (3, 4) or (4, 4), got {T.shape}")
    return T
