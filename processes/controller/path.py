"""The plan as the controller follows it: travel directions, the stop points that cut it into
pieces, the progress point, the lookahead point and the length left. A plan is (N, 3) poses
(x [m], y [m], yaw [rad]) in the map frame, or (N, 4) with the clearance [m]; xy is its (N, 2).
"""

from __future__ import annotations

import numpy as np

from zenav.common.geometry import wrap_angle

NEAREST_WINDOW = 60  # [poses] the progress point is searched this far ahead of the last one


def plan_key(plan: np.ndarray) -> tuple:
    """What tells one plan from the next: its length and its end points."""
    return (len(plan), float(plan[-1, 0]), float(plan[-1, 1]), float(plan[0, 0]), float(plan[0, 1]))


def travel_directions(path: np.ndarray) -> np.ndarray:
    """(N-1,) +1 where a segment is driven forwards (heading along it), -1 where in reverse."""
    seg = np.diff(path[:, :2], axis=0)
    along = np.cos(path[:-1, 2]) * seg[:, 0] + np.sin(path[:-1, 2]) * seg[:, 1]
    d = np.where(along < 0, -1.0, 1.0)
    return d


def stop_points(path: np.ndarray, directions: np.ndarray, corner_rad: float) -> np.ndarray:
    """Indices of the poses where the robot stops: cusps (the travel direction flips) and corners
    (the heading turns by more than corner_rad from one pose to the next; it turns on the spot)."""
    if len(path) < 3:
        return np.zeros(0, dtype=np.int64)
    flip = directions[1:] != directions[:-1]
    turn = np.abs(wrap_angle(np.diff(path[:, 2])))[:-1] > corner_rad  # [j]: at pose j + 1 (not the goal yaw)
    return np.nonzero(flip | turn)[0].astype(np.int64) + 1


def piece_end(stops: np.ndarray, progress: int, n_poses: int) -> int:
    """Index of the last pose of the piece being driven: the next stop point after the progress
    point, else the plan's last pose."""
    later = stops[stops > progress]
    return int(later[0]) if len(later) else n_poses - 1


def nearest_index(xy: np.ndarray, progress: int, end: int, position: tuple[float, float]) -> int:
    """The progress point moved on to the pose nearest `position` among the next NEAREST_WINDOW
    poses up to `end`; it never moves back."""
    window = xy[progress:min(progress + NEAREST_WINDOW, end + 1)]
    return progress + int(np.argmin(np.linalg.norm(window - position, axis=1)))


def lookahead_point(path_xy: np.ndarray, start_idx: int, distance_m: float) -> np.ndarray:
    """The point `distance_m` of arc length along the path from path_xy[start_idx] (or its end)."""
    seg = np.linalg.norm(np.diff(path_xy[start_idx:], axis=0), axis=1)
    if len(seg) == 0:
        return path_xy[-1]
    cum = np.cumsum(seg)
    i = int(np.searchsorted(cum, distance_m))
    if i >= len(seg):
        return path_xy[-1]
    before = cum[i] - seg[i]
    t = (distance_m - before) / seg[i] if seg[i] > 0 else 0.0
    a, b = path_xy[start_idx + i], path_xy[start_idx + i + 1]
    return a + t * (b - a)


def remaining_length(piece_xy: np.ndarray, progress: int, position: tuple[float, float]) -> float:
    """Length [m] left to the piece's end: from `position` to the progress point, then along the
    piece."""
    along = float(np.linalg.norm(np.diff(piece_xy[progress:], axis=0), axis=1).sum())
    return along + float(np.linalg.norm(piece_xy[progress] - position))
