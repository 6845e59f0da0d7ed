"""How close the robot came to the world: exact footprint clearance to the scenario's solids along
the ground-truth drive, and the summary's navigation figures.

The footprint is the rectangle of zenav.common.footprint (base_link at its centre, x forward); the
solids are boxes, so the clearance is exact (polygon to polygon), not the planner's disc cover.
"""

from __future__ import annotations

import numpy as np

from zenav.common.footprint import points_in_rectangle, rectangle_corners
from zenav.common.scenario.world import solids


def _segments_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (..., 2) to segments a-b (..., 2), broadcast."""
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - p, axis=-1)


def _inside_convex(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """p (N, 2) inside the convex polygon poly (M, 2, counter-clockwise or clockwise)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    e = b - a
    rel = p[:, None, :] - a[None]
    cross = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]
    return np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1)


def footprint_clearance_to_boxes(poses: np.ndarray, length_m: float, width_m: float,
                                 boxes: list[np.ndarray]) -> np.ndarray:
    """(N,) exact distance [m] from the footprint at each pose to the nearest box (4x2 corners);
    0 where they touch or overlap. Convex polygons: the distance is a vertex-to-edge distance."""
    poses = np.atleast_2d(poses)
    n = len(poses)
    # the corners of every pose at once, in this order of operations (rectangle_corners, per pose,
    # rounds differently in the last bit)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    hl, hw = length_m / 2, width_m / 2
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    robot = np.empty((n, 4, 2))
    robot[..., 0] = poses[:, 0, None] + c[:, None] * local[:, 0] - s[:, None] * local[:, 1]
    robot[..., 1] = poses[:, 1, None] + s[:, None] * local[:, 0] + c[:, None] * local[:, 1]
    out = np.full(n, np.inf)
    for box in boxes:
        ba, bb = box, np.roll(box, -1, axis=0)
        ra, rb = robot, np.roll(robot, -1, axis=1)
        # robot corners (n, 4) against box edges (4)
        d1 = _segments_distance(robot[:, :, None, :], ba[None, None], bb[None, None]).min(axis=(1, 2))
        # box corners (4) against robot edges (n, 4)
        d2 = _segments_distance(box[None, :, None, :], ra[:, None], rb[:, None]).min(axis=(1, 2))
        d = np.minimum(d1, d2)
        overlap = _inside_convex(robot.reshape(-1, 2), box).reshape(n, 4).any(axis=1)
        overlap |= _box_corner_in_robot(box, poses, length_m, width_m)
        d[overlap] = 0.0
        out = np.minimum(out, d)
    return out


def _box_corner_in_robot(box: np.ndarray, poses: np.ndarray, length_m: float,
                         width_m: float) -> np.ndarray:
    """(N,) whether a corner of box (4, 2) lies inside the footprint at each of poses (N, 3)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    dx = box[None, :, 0] - poses[:, 0, None]
    dy = box[None, :, 1] - poses[:, 1, None]
    base = np.stack((c[:, None] * dx + s[:, None] * dy, -s[:, None] * dx + c[:, None] * dy), axis=-1)
    inside = points_in_rectangle(base.reshape(-1, 2), length_m, width_m, 0.0)
    return inside.reshape(len(poses), 4).any(axis=1)


def ground_truth_clearance(scenario, poses: np.ndarray) -> np.ndarray:
    """(N,) distance [m] from the robot's footprint at each ground-truth pose (N, 3) to the nearest
    solid of the scenario's world (zenav.common.scenario.world.solids) that reaches the robot's
    height band."""
    r = scenario.robot
    boxes = []
    for sol in solids(scenario):
        lo, hi = sol.z_range
        if hi < 0.0 or lo > r.height_m:
            continue
        boxes.append(rectangle_corners((sol.center[0], sol.center[1], sol.yaw), 2 * sol.half[0], 2 * sol.half[1]))
    if not len(poses) or not boxes:
        return np.full(len(poses), np.inf)
    return footprint_clearance_to_boxes(poses, r.length_m, r.width_m, boxes)


def navigation_figures(scenario, gt_poses: np.ndarray, planner_stats: dict) -> dict:
    """The summary's `navigation` block: ground-truth footprint clearance, planning time, and the
    planner's queries by reason (every query: the first plan to each goal and failed ones too; the
    replans are counted in the `path` block)."""
    clear = ground_truth_clearance(scenario, gt_poses)
    times = np.asarray(planner_stats.get("planning_time_s", []), dtype=float)
    return {
        "min_clearance_m": float(clear.min()) if len(clear) else None,
        "clearance_p5_m": float(np.percentile(clear, 5)) if len(clear) else None,
        "planner": planner_stats.get("planner"),
        "motion_model": planner_stats.get("motion_model"),
        "planning_queries": int(len(times)),
        "planning_time_p50_s": float(np.median(times)) if len(times) else None,
        "planning_time_max_s": float(times.max()) if len(times) else None,
        "planning_failures": planner_stats.get("failures"),
        "query_reasons": planner_stats.get("replan_reasons", {}),
    }
