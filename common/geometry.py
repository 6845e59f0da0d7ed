"""Planar geometry: angle wrapping, yaw <-> quaternion (xyzw, as ROS and Rerun use), SE2 transforms."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a):
    """Wrap to [-pi, pi). Works on floats and arrays."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def quat_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by `yaw` [rad] about +z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def yaw_from_quat(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaws_from_quats(q: np.ndarray) -> np.ndarray:
    """(N,) yaw_from_quat of (N, 4) quaternions (x, y, z, w), vectorised."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def transform_points(world_from_base: tuple[float, float, float], pts: np.ndarray) -> np.ndarray:
    """Apply the SE2 pose (x, y, yaw) to (N, 2) points in the base frame."""
    x, y, yaw = world_from_base
    c, s = math.cos(yaw), math.sin(yaw)
    return np.column_stack((x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]))


def compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """SE2 a * b: the pose b (in a's frame) expressed in the frame a is given in."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], float(wrap_angle(a[2] + b[2])))


def lidar_pose(base: tuple[float, float, float], mount_xyz: tuple[float, float, float]):
    """world_from_lidar (x [m], y [m], yaw [rad]) = world_from_base composed with base_from_lidar,
    the LiDAR mounted at mount_xyz [m] in the base frame, facing forward (its height is not planar).
    Written out rather than through compose: the yaw is passed through unwrapped, and the sums in
    this order are what the recordings hold."""
    x, y, yaw = base
    mx, my, _ = mount_xyz
    return (x + mx * math.cos(yaw) - my * math.sin(yaw), y + mx * math.sin(yaw) + my * math.cos(yaw), yaw)


def invert(a: tuple[float, float, float]) -> tuple[float, float, float]:
    """SE2 inverse: compose(invert(a), a) is the identity."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], float(wrap_angle(-a[2])))


def point_to_polyline_distance(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance [m] from each of (N, 2) points to the polyline (M, 2); M == 1 is a point."""
    pts = np.atleast_2d(pts)
    if len(poly) == 1:
        return np.linalg.norm(pts - poly[0], axis=1)
    a, b = poly[:-1], poly[1:]
    ab = b - a
    len2 = np.maximum((ab * ab).sum(axis=1), 1e-18)
    out = np.empty(len(pts))
    for start in range(0, len(pts), 2048):  # bounded memory: chunk x segments
        p = pts[start:start + 2048, None, :]
        t = np.clip(((p - a) * ab).sum(axis=2) / len2, 0.0, 1.0)
        d = np.linalg.norm(p - (a + t[..., None] * ab), axis=2)
        out[start:start + 2048] = d.min(axis=1)
    return out
