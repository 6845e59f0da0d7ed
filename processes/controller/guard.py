"""The collision guard, on the latest scan (and 3D points) whatever the plan says: it caps speed so
the robot stops guard_stop_gap_m short of the first return that the footprint, grown by
guard_margin_m, would meet along the commanded arc, and holds a turn on the spot that would sweep a
corner into a return. Obstacle points are (N, 2) in base_link [m].
"""

from __future__ import annotations

import math

import numpy as np

from zenav.common.footprint import points_in_rectangle
from zenav.common.scenario.params import ControllerParams, RobotParams

GUARD_STEP_M = 0.05  # [m] arc-length step of the guard's sweep
TURN_GUARD_RAD = 0.3  # [rad] of turn on the spot the guard looks ahead
FLOOR_Z_M = 0.05  # [m] 3D returns below this are the floor, not obstacles


def scan_points_base(ranges: np.ndarray, angle_min: float, angle_increment: float, range_min: float,
                     range_max: float, base_from_lidar_xy: tuple[float, float]) -> np.ndarray:
    """(N, 2) base-frame end points [m] of the valid returns of a planar scan (lidar yaw = base yaw)."""
    r = np.asarray(ranges, dtype=float)
    a = angle_min + angle_increment * np.arange(len(r))
    ok = np.isfinite(r) & (r > range_min) & (r < range_max)
    return np.column_stack((base_from_lidar_xy[0] + r[ok] * np.cos(a[ok]),
                            base_from_lidar_xy[1] + r[ok] * np.sin(a[ok])))


def points_in_height_band(xyz_base: np.ndarray, z_min_m: float, z_max_m: float) -> np.ndarray:
    """(M, 2) base-frame x, y of the 3D points (N, 3) with z_min_m <= z <= z_max_m: the returns
    the robot can hit."""
    keep = (xyz_base[:, 2] >= z_min_m) & (xyz_base[:, 2] <= z_max_m)
    return xyz_base[keep, :2]


def arc_poses(curvature: float, length_m: float, step_m: float) -> np.ndarray:
    """(N, 3) base-frame poses every step_m along the arc of `curvature` [1/m] from the origin."""
    s = np.arange(0.0, length_m + 1e-9, step_m)
    th = curvature * s
    if abs(curvature) < 1e-6:
        return np.column_stack((s, np.zeros_like(s), np.zeros_like(s)))
    return np.column_stack((np.sin(th) / curvature, (1 - np.cos(th)) / curvature, th))


def free_arc_length(points_base: np.ndarray, curvature: float, horizon_m: float, length_m: float,
                    width_m: float, margin_m: float) -> float:
    """Arc length [m] the footprint (grown by margin_m) can drive along `curvature` before it
    contains one of the base-frame obstacle points (N, 2); horizon_m when none is met."""
    if not len(points_base):
        return horizon_m
    reach = horizon_m + math.hypot(length_m, width_m)
    pts = points_base[np.einsum("ij,ij->i", points_base, points_base) < reach * reach]
    if not len(pts):
        return horizon_m
    poses = arc_poses(curvature, horizon_m, GUARD_STEP_M)
    # every pose at once; math.cos/sin per pose rather than np.cos/sin, whose last bit can differ,
    # so each pose's frame is exactly the scalar one
    c = np.array([math.cos(th) for th in poses[:, 2]])[:, None]
    s = np.array([math.sin(th) for th in poses[:, 2]])[:, None]
    dx, dy = pts[None, :, 0] - poses[:, 0, None], pts[None, :, 1] - poses[:, 1, None]
    local = np.stack((c * dx + s * dy, -s * dx + c * dy), axis=-1)
    hit = points_in_rectangle(local.reshape(-1, 2), length_m, width_m, margin_m).reshape(len(poses), -1)
    first = np.flatnonzero(hit.any(axis=1))
    if not len(first):
        return horizon_m
    x, y, th = poses[first[0]]
    return float(math.hypot(x, y) if abs(curvature) < 1e-6 else abs(th / curvature))


def guard_speed(obstacles: np.ndarray, curvature: float, sign: float, p: ControllerParams,
                r: RobotParams) -> float:
    """Speed cap [m/s] from the obstacles on the arc of `curvature` [1/m] ahead (behind, when
    reversing: sign -1); inf when the arc is free out to guard_horizon_m."""
    pts = obstacles if sign > 0 else obstacles * (-1.0, 1.0)
    free = free_arc_length(pts, curvature if sign > 0 else -curvature, p.guard_horizon_m,
                           r.length_m, r.width_m, p.guard_margin_m)
    if free >= p.guard_horizon_m:
        return math.inf
    return math.sqrt(2 * r.max_linear_decel_mps2 * max(free - p.guard_stop_gap_m, 0.0))


def guard_turn(obstacles: np.ndarray, w: float, p: ControllerParams, r: RobotParams) -> float:
    """0 instead of the yaw rate w when turning on the spot by up to TURN_GUARD_RAD would sweep the
    footprint (grown by half the guard margin) into an obstacle point; w otherwise."""
    if w == 0.0 or not len(obstacles):
        return w
    pts = obstacles[np.einsum("ij,ij->i", obstacles, obstacles)
                    < (r.circumscribed_radius_m + p.guard_margin_m) ** 2]
    for th in np.arange(0.05, TURN_GUARD_RAD + 1e-9, 0.05) * math.copysign(1.0, w):
        c, s = math.cos(th), math.sin(th)
        local = np.column_stack((c * pts[:, 0] + s * pts[:, 1], -s * pts[:, 0] + c * pts[:, 1]))
        if points_in_rectangle(local, r.length_m, r.width_m, p.guard_margin_m / 2).any():
            return 0.0
    return w
