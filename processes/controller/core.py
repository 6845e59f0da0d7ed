"""Regulated pure pursuit along the plan (Nav2's RPP) with a collision guard, one tick at a time.

The plan is driven piece by piece (path.py): a piece ends at a stop point, a Reeds-Shepp cusp (the
robot stops and reverses) or a corner sharper than corner_stop_rad (it stops and turns on the spot
there, so corners are not cut), and starts with a turn on the spot to its heading when far off it.
Within a piece the carrot is the lookahead point; the robot turns on the spot when the carrot is
more than rotate_in_place_rad off its heading, else follows the arc to it at the speed the
regulation rules allow (regulation.py), capped by the guard (guard.py). At the goal it turns to the
goal's yaw and reports "arrived" once stopped within the tolerances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zenav.common.geometry import wrap_angle
from zenav.common.scenario.params import ControllerParams, RobotParams
from zenav.processes.controller.guard import guard_speed, guard_turn
from zenav.processes.controller.path import (
    lookahead_point,
    nearest_index,
    piece_end,
    plan_key,
    remaining_length,
    stop_points,
    travel_directions,
)
from zenav.processes.controller.regulation import (
    approach_velocity_scaling,
    curvature_constraint,
    limited_command,
    lookahead_distance,
    proximity_constraint,
    rotate_to_heading,
)

STOP_REACHED_M = 0.05  # [m] at a stop point this close, the next piece starts
START_ALIGNED_RAD = 0.05  # [rad] a turn on the spot at a piece's start ends this close to its heading


@dataclass
class Command:
    v: float  # [m/s]
    w: float  # [rad/s]
    mode: str  # "idle", "rotate", "track", "align", "arrived"
    guard_mps: float = math.inf  # the collision guard's speed cap this tick


class ControllerCore:
    """`step` takes the tick's pose estimate, plan and goal and returns the command."""

    def __init__(self, params: ControllerParams, robot: RobotParams):
        self.params, self.robot = params, robot
        self.v = 0.0
        self.w = 0.0
        self.progress = 0  # index of the closest plan point; only moves forward along one plan
        self.plan_id = None
        self.directions = np.zeros(0)
        self.stops = np.zeros(0, dtype=np.int64)  # plan indices where the robot stops: cusps, corners
        self.piece_start = False  # at the start of a piece: first turn to its heading if far off it
        self.turning = False
        self.arrived = False
        self.aligning = False
        self.obstacles = np.zeros((0, 2))  # base-frame points the guard steers clear of

    def set_obstacles(self, points_base: np.ndarray) -> None:
        """(N, 2) obstacle points in base_link [m] from the latest scan (and 3D points)."""
        self.obstacles = np.asarray(points_base, dtype=float).reshape(-1, 2)

    def step(self, pose: tuple[float, float, float], plan: np.ndarray | None,
             goal: tuple[float, float, float]) -> Command:
        """One tick: pose (x, y, yaw) of the estimate, plan (N, 3) or (N, 4) with clearance, goal."""
        p = self.params
        x, y, yaw = pose
        dist_goal = math.hypot(goal[0] - x, goal[1] - y)
        if self.arrived:
            return self._limited(0.0, 0.0, "arrived")
        if plan is not None and len(plan) >= 2:
            self._adopt(plan)
        near = dist_goal < p.goal_tolerance_m and self._on_last_piece()
        if near or (self.aligning and dist_goal < 3 * p.goal_tolerance_m):
            return self._align(wrap_angle(goal[2] - yaw))
        self.aligning = False
        if plan is None or len(plan) < 2:
            return self._limited(0.0, 0.0, "idle")
        return self._track(pose, plan, goal, dist_goal)

    def brake(self) -> Command:
        """Decelerate to a stop within the limits (no usable estimate this tick)."""
        return self._limited(0.0, 0.0, "idle")

    def _align(self, err: float) -> Command:
        """At the goal: turn on the spot to its yaw (err [rad] away); arrived once there and stopped."""
        p = self.params
        self.aligning = True
        if abs(err) < p.goal_yaw_tolerance_rad and abs(self.v) < 0.02 and abs(self.w) < 0.05:
            self.arrived = True
            return self._limited(0.0, 0.0, "arrived")
        return self._limited(0.0, self._turn(err), "align")

    def _track(self, pose: tuple[float, float, float], plan: np.ndarray, goal: tuple[float, float, float],
               dist_goal: float) -> Command:
        """Pure pursuit along the piece up to the next stop point (the whole plan unless it stops)."""
        p = self.params
        x, y, yaw = pose
        xy = plan[:, :2]
        end = piece_end(self.stops, self.progress, len(xy))
        if end < len(xy) - 1 and np.hypot(*(xy[end] - (x, y))) < STOP_REACHED_M:
            self.progress, self.piece_start = end, True
            return self.step(pose, plan, goal)
        self.progress = nearest_index(xy, self.progress, end, (x, y))
        i = min(self.progress, len(self.directions) - 1)
        sign = float(self.directions[i])
        heading = yaw if sign > 0 else wrap_angle(yaw + math.pi)
        if self.piece_start:  # a piece (a new plan, or after a stop point) starts with its heading
            err = wrap_angle(plan[i, 2] - yaw)
            if abs(err) > p.corner_stop_rad or (self.turning and abs(err) > START_ALIGNED_RAD):
                self.turning = True
                return self._limited(0.0, self._turn(err), "rotate")
            self.piece_start = self.turning = False
        lookahead = lookahead_distance(self.v, p)
        piece = xy[:end + 1]
        target = lookahead_point(piece, self.progress, lookahead)
        alpha = wrap_angle(math.atan2(target[1] - y, target[0] - x) - heading)
        if abs(alpha) > p.rotate_in_place_rad:
            return self._limited(0.0, self._turn(alpha), "rotate")
        ld = max(float(np.linalg.norm(target - (x, y))), 1e-3)
        curvature = 2.0 * math.sin(alpha) / ld
        v = self._regulated_speed(plan, piece, curvature, lookahead, (x, y), dist_goal)
        guard = guard_speed(self.obstacles, sign * curvature, sign, p, self.robot)
        v = min(v, guard)
        return self._limited(sign * v, sign * v * curvature, "track", guard)

    def _regulated_speed(self, plan: np.ndarray, piece: np.ndarray, curvature: float, lookahead: float,
                         position: tuple[float, float], dist_goal: float) -> float:
        """Cruise speed [m/s] after the curvature, proximity and approach rules; the approach is to
        the piece's end, and to the goal on the last piece."""
        p = self.params
        v = curvature_constraint(p.cruise_speed_mps, curvature, p)
        if plan.shape[1] > 3:
            ahead = plan[self.progress:self.progress + max(2, int(lookahead / 0.05)), 3]
            v = proximity_constraint(v, float(ahead.min()), p)
        remaining = remaining_length(piece, self.progress, position)
        if len(piece) == len(plan):
            remaining = max(min(remaining, dist_goal + 0.1), dist_goal)
        return approach_velocity_scaling(v, remaining, self.robot.max_linear_decel_mps2, p)

    def _adopt(self, plan: np.ndarray) -> None:
        """A new plan starts over: progress at its first pose, a piece start, its stop points."""
        key = plan_key(plan)
        if key != self.plan_id:
            self.plan_id, self.progress = key, 0
            self.piece_start, self.turning = True, False
            self.directions = travel_directions(plan)
            self.stops = stop_points(plan, self.directions, self.params.corner_stop_rad)

    def _on_last_piece(self) -> bool:
        """No stop point left between the progress point and the end of the plan (or no plan)."""
        return not bool((self.stops > self.progress).any())

    def _turn(self, err: float) -> float:
        """The yaw rate of a turn on the spot toward a heading err [rad] away, held by the guard."""
        w = rotate_to_heading(err, self.params.heading_gain, self.robot)
        return guard_turn(self.obstacles, w, self.params, self.robot)

    def _limited(self, v: float, w: float, mode: str, guard: float = math.inf) -> Command:
        self.v, self.w = limited_command(v, w, self.v, self.w, self.robot)
        return Command(self.v, self.w, mode, guard)
