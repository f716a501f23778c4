"""Pixel <-> camera-frame point maps (RealSense convention: x right, y down, z forward)."""

from __future__ import annotations

import numpy as np

from perception.frame import Intrinsics

_UNDISTORT_ITERATIONS = 10  # as librealsense's rs2_deproject_pixel_to_point


def normalized_rays(u: np.ndarray, v: np.ndarray, k: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalised coordinates (x/z, y/z) of pixels (u, v); any matching shapes.

    Same maths as librealsense's ``rs2_deproject_pixel_to_point`` (≥ 2.54): no distortion, or
    ten fixed-point iterations for the (inverse) Brown-Conrady models.
    """
    x0 = (np.asarray(u, dtype=np.float64) - k.ppx) / k.fx
    y0 = (np.asarray(v, dtype=np.float64) - k.ppy) / k.fy
    if k.model == "none" or not any(k.coeffs):
        return x0, y0
    c0, c1, c2, c3, c4 = k.coeffs
    x, y = x0, y0
    for _ in range(_UNDISTORT_ITERATIONS):
        r2 = x * x + y * y
        icdist = 1.0 / (1.0 + ((c4 * r2 + c1) * r2 + c0) * r2)
        xq, yq = (x / icdist, y / icdist) if k.model == "inverse_brown_conrady" else (x, y)
        dx = 2.0 * c2 * xq * yq + c3 * (r2 + 2.0 * xq * xq)
        dy = 2.0 * c3 * xq * yq + c2 * (r2 + 2.0 * yq * yq)
        x = (x0 - dx) * icdist
        y = (y0 - dy) * icdist
    return x, y


def deproject(u: np.ndarray, v: np.ndarray, z: np.ndarray, k: Intrinsics) -> np.ndarray:
    """Camera-frame points (..., 3) of pixels (u, v) at depth z (m); inputs of one shape."""
    x, y = normalized_rays(u, v, k)
    z = np.asarray(z, dtype=np.float64)
    return np.stack([x * z, y * z, z], axis=-1)


def project(points: np.ndarray, k: Intrinsics) -> np.ndarray:
    """Pinhole pixel coordinates (..., 2) of camera-frame points (..., 3); distortion ignored."""
    p = np.asarray(points, dtype=np.float64)
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack([k.fx * p[..., 0] / z + k.ppx, k.fy * p[..., 1] / z + k.ppy], axis=-1)


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply the 4x4 rigid transform `T` to points (n, 3)."""
    return points @ T[:3, :3].T + T[:3, 3]
