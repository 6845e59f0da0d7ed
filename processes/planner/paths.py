"""Plans as the robot drives them: an x-y polyline resampled with the heading along each segment
and turns on the spot at its corners, shortened by string pulling, and the clearance each pose must
keep (the asked clearance, relaxed near a start or goal that has less itself)."""

from __future__ import annotations

import math

import numpy as np

from zenav.common.footprint import GridFootprint
from zenav.common.geometry import wrap_angle
from zenav.common.scenario.params import PlannerParams

END_RELAX_M = 0.5  # [m] within this of the start (or goal) a state only has to be collision-free
END_MIN_CLEARANCE_M = 0.02  # [m] what "collision-free" keeps near the ends
END_SLACK_M = 0.02  # [m] near an end closer than that, states may be this much closer than the end


def tangent_yaws(xy: np.ndarray, goal_yaw: float) -> np.ndarray:
    """Heading along an (N, 2) polyline: each point's yaw is that of the segment leaving it, the
    last point's that of the segment into it; a one-point path takes goal_yaw. (The robot's heading
    before the path sets no point's yaw: it turns away from it on the spot.)"""
    seg = np.diff(xy, axis=0)
    if not len(seg):
        return np.array([goal_yaw])
    yaw = np.arctan2(seg[:, 1], seg[:, 0])
    return np.append(yaw, yaw[-1])


def resample(xy: np.ndarray, spacing_m: float) -> np.ndarray:
    """(M, 2) polyline -> (N, 2) points every <= spacing_m along it, ends kept."""
    out = [xy[:1]]
    for a, b in zip(xy[:-1], xy[1:]):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing_m)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.vstack(out)


def turn_poses(x: float, y: float, yaw0: float, yaw1: float, step_rad: float = 0.1) -> np.ndarray:
    """Poses of a turn on the spot at (x, y) from yaw0 to yaw1 the short way."""
    d = float(wrap_angle(yaw1 - yaw0))
    n = max(1, int(math.ceil(abs(d) / step_rad)))
    yaw = yaw0 + d * np.arange(n + 1) / n
    return np.column_stack((np.full(n + 1, x), np.full(n + 1, y), yaw))


def end_need(fp: GridFootprint, pose, need: float) -> float:
    """What a state near this end must keep: `need`, or less when the end itself has less (at
    worst a little less than the end has: the robot can always leave where it stands, and reach a
    goal the conservative footprint cover sees too close; the controller's guard has the last word)."""
    c = fp.clearance(*pose)
    return need if c >= need else min(END_MIN_CLEARANCE_M, c - END_SLACK_M)


def required_clearances(fp: GridFootprint, xy: np.ndarray, start, goal, need: float) -> np.ndarray:
    """(N,) clearance [m] poses at xy must keep: `need`, relaxed near an end that has less itself."""
    required = np.full(len(xy), need)
    for end in (start, goal):
        near = np.linalg.norm(xy - np.asarray(end[:2]), axis=1) < END_RELAX_M
        required[near] = np.minimum(required[near], end_need(fp, end, need))
    return required


def _segment_ok(fp: GridFootprint, a: np.ndarray, b: np.ndarray, start, goal, need: float,
                spacing: float) -> bool:
    n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing)))
    xy = a + (np.arange(n + 1)[:, None] / n) * (b - a)
    yaw = math.atan2(b[1] - a[1], b[0] - a[0])
    poses = np.column_stack((xy, np.full(n + 1, yaw)))
    return bool((fp.clearances(poses) >= required_clearances(fp, xy, start, goal, need) - 1e-9).all())


def shortcut(fp: GridFootprint, xy: np.ndarray, start, goal, need: float,
             spacing: float) -> np.ndarray:
    """Greedy string pulling of an (M, 2) polyline: from each kept vertex, straight to the farthest
    vertex the footprint (heading along the segment) can reach keeping `need`."""
    keep = [0]
    i = 0
    while i < len(xy) - 1:
        j = len(xy) - 1
        while j > i + 1 and not _segment_ok(fp, xy[i], xy[j], start, goal, need, spacing):
            j -= 1
        keep.append(j)
        i = j
    return xy[keep]


def drivable(fp: GridFootprint, xy: np.ndarray, start, goal, params: PlannerParams,
             need: float) -> np.ndarray | None:
    """An x-y polyline as the robot drives it (heading along each segment, turns on the spot at the
    start, the corners and the goal), shortcut, then checked with the footprint; (N, 4) with
    clearance, or None where it is not drivable."""
    if params.simplify:
        xy = shortcut(fp, xy, start, goal, need, params.waypoint_spacing_m)
    xy = resample(xy, params.waypoint_spacing_m)
    yaw = tangent_yaws(xy, goal[2])
    poses = np.column_stack((xy, yaw))
    # the turns on the spot: at the start, at every corner, at the goal
    turns = [turn_poses(xy[0, 0], xy[0, 1], start[2], yaw[0])]
    for i in np.nonzero(np.abs(wrap_angle(np.diff(yaw))) > 1e-3)[0] + 1:
        turns.append(turn_poses(xy[i, 0], xy[i, 1], yaw[i - 1], yaw[i]))
    turns.append(turn_poses(xy[-1, 0], xy[-1, 1], yaw[-1], goal[2]))
    checks = np.vstack([poses] + turns)
    if (fp.clearances(checks) < required_clearances(fp, checks[:, :2], start, goal, need) - 1e-9).any():
        return None
    poses[-1, 2] = goal[2]
    return np.column_stack((poses, fp.clearances(poses)))
