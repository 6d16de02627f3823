"""LiDAR -> image projection and sparse depth maps (KITTI calibration, data-spec section 1).

Pixel convention: pixel centres sit at integer coordinates (0-based), so the point projected at
``(u, v)`` lands in column ``floor(u + 0.5)`` and row ``floor(v + 0.5)``. Exact halves therefore
round **up** (towards +inf), consistently on the whole image; numpy's ``round`` (half to even) would
split ``x.5`` coordinates between two neighbours depending on parity, which is not a geometric rule.
"""

from __future__ import annotations

import numpy as np

from psvdata.geometry._checks import as_matrix, check_image_size, pad44
from psvdata.geometry._kernels import project_nearest


def velo_to_image_matrix(P2: np.ndarray, R0_rect: np.ndarray, Tr_velo_to_cam: np.ndarray) -> np.ndarray:
    """The (3,4) matrix ``P2 @ R0(4x4) @ Tr_velo_to_cam(4x4)`` mapping velodyne points to image_2.

    Args:
        P2: (3,4) projection matrix of the left colour camera.
        R0_rect: (3,3) rectifying rotation (a (4,4) padded one is accepted).
        Tr_velo_to_cam: (3,4) velodyne -> camera transform (a (4,4) one is accepted).

    Returns:
        (3,4) float64 matrix; ``M @ [X, Y, Z, 1]`` gives homogeneous pixel coordinates.
    """
    p2 = as_matrix(P2, "P2", ((3, 4),))
    r0 = as_matrix(R0_rect, "R0_rect", ((3, 3), (4, 4)))
    tr = as_matrix(Tr_velo_to_cam, "Tr_velo_to_cam", ((3, 4), (4, 4)))
    return p2 @ pad44(r0) @ pad44(tr)


def _check_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"points: expected shape (N, 3) or (N, 4), got {pts.shape}")
    if not np.issubdtype(pts.dtype, np.floating):
        raise ValueError(f"points: expected a floating-point array, got dtype {pts.dtype}")
    return pts


def _project(pts: np.ndarray, matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates of the points in front of the camera: (M,) u, (M,) v, (M,) z, float64."""
    xyz = pts[:, :3].T.astype(np.float64)  # (3, N), rows contiguous
    z = matrix[2, :3] @ xyz + matrix[2, 3]
    front = z > 0
    xyz, z = xyz[:, front], z[front]
    uv = matrix[:2, :3] @ xyz
    uv += matrix[:2, 3:4]
    uv /= z
    return uv[0], uv[1], z


def project_points(
    points: np.ndarray, P2: np.ndarray, R0_rect: np.ndarray, Tr_velo_to_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Project velodyne points into image_2, keeping those in front of the camera (``x[2] > 0``).

    Args:
        points: (N,3) or (N,4) float velodyne points in metres (a 4th reflectance column is ignored).
        P2, R0_rect, Tr_velo_to_cam: calibration matrices as in the KITTI calib file.

    Returns:
        ``uv`` (M,2) float64 pixel coordinates (u = column, v = row, centres at integers) and ``z``
        (M,) float64 depth = third projective coordinate, in metres, for the M points with z > 0,
        in input order. Points outside the image are not removed.
    """
    pts = _check_points(points)
    u, v, z = _project(pts, velo_to_image_matrix(P2, R0_rect, Tr_velo_to_cam))
    return np.stack([u, v], axis=1), z


def lidar_to_depth(
    points: np.ndarray,
    P2: np.ndarray,
    R0_rect: np.ndarray,
    Tr_velo_to_cam: np.ndarray,
    height: int,
    width: int,
) -> np.ndarray:
    """Sparse depth map of a velodyne scan in image_2 (exact rule of data-spec section 1).

    A point goes to column ``floor(u + 0.5)``, row ``floor(v + 0.5)`` (halves round up, see the module
    docstring); points outside ``0 <= col < width``, ``0 <= row < height`` or with ``z <= 0`` are
    dropped; the depth stored is ``z``; when several points land in one pixel the nearest wins.
    An empty scan, or one entirely behind the camera, gives an all-zero map (callers decide whether
    that is an error). One pass over the points in a numba loop
    (:func:`psvdata.geometry._kernels.project_nearest`).

    Args:
        points: (N,3) or (N,4) float velodyne points in metres.
        P2, R0_rect, Tr_velo_to_cam: calibration matrices as in the KITTI calib file.
        height, width: image size in pixels.

    Returns:
        (height, width) float32 depth in metres, 0 where no point landed.
    """
    pts = _check_points(points)
    if pts.dtype not in (np.float32, np.float64):  # the kernel's two types (float16, big-endian ...)
        pts = pts.astype(np.float64)
    h, w = check_image_size(height, width)
    depth = np.empty((h, w), np.float32)
    project_nearest(pts, velo_to_image_matrix(P2, R0_rect, Tr_velo_to_cam), depth)
    return depth
