"""controller: regulated pure pursuit along the plan (Nav2's RPP) with a collision guard.

Subscribes: clock, estimate/<drive-with> (60 Hz), plan (10 Hz, 3 ticks old; pose z = clearance [m]),
goal_pose (latched), scan (10 Hz) and, when a 3D LiDAR is fitted, points (10 Hz, base_link frame),
map_odom (10 Hz, 3 ticks old): the estimate is driven by in the map frame (common/drive_pose.py).
Goals: goal_pose only starts the run; the goal driven to is the scenario's goals in order,
advanced on plan ticks from the drive estimate (common/goals.py GoalSequence), so planner and
controller switch at the same tick.
Publishes: cmd_vel (TwistStamped) at every tick; events {"kind": "arrived"} once, when the estimate
is within goal_tolerance_m and goal_yaw_tolerance_rad of the goal and the robot is stopped.

Regulation (each a pure function below, as Nav2 names them): lookahead scales with speed; speed
scales down on curves tighter than regulated_min_radius_m, where the plan's clearance is below
proximity_clearance_m, and within approach_distance_m of the goal or of a stop point: a Reeds-Shepp
cusp (the robot stops and reverses) or a corner of the plan sharper than corner_stop_rad (it stops
and turns on the spot there, so corners are not cut); it turns on the spot when the carrot is more than
rotate_in_place_rad off its heading; the study's acceleration limits bound every command. The guard
then caps speed so the robot stops guard_stop_gap_m short of the first scan (or 3D) return that
the footprint, grown by guard_margin_m, would meet along the commanded arc, whatever the plan says,
and holds a turn on the spot that would sweep a corner into a return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zenav.common.protocol.clock import DT_S
from zenav.common.footprint import points_in_rectangle
from zenav.common.geometry import wrap_angle
from zenav.common.drive_pose import DriveInputs
from zenav.common.scenario.params import ControllerParams, RobotParams
from zenav.common.protocol.topics import LIVE_EVERY_TICKS

STOP_REACHED_M = 0.05  # [m] at a stop point this close, the next piece starts
START_ALIGNED_RAD = 0.05  # [rad] a turn on the spot at a piece's start ends this close to its heading
GUARD_STEP_M = 0.05  # [m] arc-length step of the guard's sweep
TURN_GUARD_RAD = 0.3  # [rad] of turn on the spot the guard looks ahead
FLOOR_Z_M = 0.05  # [m] 3D returns below this are the floor, not obstacles


# ---- core ---------------------------------------------------------------------------------------
@dataclass
class Command:
    v: float  # [m/s]
    w: float  # [rad/s]
    mode: str  # "idle", "rotate", "track", "align", "arrived"
    guard_mps: float = math.inf  # the collision guard's speed cap this tick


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


def lookahead_distance(v: float, p: ControllerParams) -> float:
    """Nav2 getLookAheadDistance: |v| * lookahead_time_s, clipped to [lookahead_m, max_lookahead_m]."""
    return float(np.clip(abs(v) * p.lookahead_time_s, p.lookahead_m, p.max_lookahead_m))


def curvature_constraint(v: float, curvature: float, p: ControllerParams) -> float:
    """Nav2 curvatureConstraint: slower on curves tighter than regulated_min_radius_m."""
    radius = abs(1.0 / curvature) if curvature != 0 else math.inf
    if radius < p.regulated_min_radius_m:
        return max(v * radius / p.regulated_min_radius_m, p.min_regulated_speed_mps)
    return v


def proximity_constraint(v: float, clearance_m: float, p: ControllerParams) -> float:
    """Nav2 costConstraint, with the plan's clearance as the distance to obstacles."""
    if clearance_m < p.proximity_clearance_m:
        return max(v * max(clearance_m, 0.0) / p.proximity_clearance_m, p.min_regulated_speed_mps)
    return v


def approach_velocity_scaling(v: float, remaining_m: float, decel_mps2: float, p: ControllerParams) -> float:
    """Nav2 approachVelocityScaling, and never faster than a stop within half the deceleration limit."""
    if remaining_m < p.approach_distance_m:
        v = max(v * remaining_m / p.approach_distance_m, p.min_approach_speed_mps)
    return min(v, math.sqrt(2 * 0.5 * decel_mps2 * max(remaining_m, 0.0)) + p.min_approach_speed_mps * 0.5)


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
    # every pose at once (a Python loop over the poses cost ~1 ms a tick); math.cos/sin as before,
    # so the result is bit for bit the loop's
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


class ControllerCore:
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
            self.aligning = True
            err = wrap_angle(goal[2] - yaw)
            if abs(err) < p.goal_yaw_tolerance_rad and abs(self.v) < 0.02 and abs(self.w) < 0.05:
                self.arrived = True
                return self._limited(0.0, 0.0, "arrived")
            return self._limited(0.0, self._guard_turn(self._turn_rate(err)), "align")
        self.aligning = False
        if plan is None or len(plan) < 2:
            return self._limited(0.0, 0.0, "idle")
        xy = plan[:, :2]
        # the piece up to the next cusp (the whole plan unless it reverses somewhere)
        d = self.directions
        later = self.stops[self.stops > self.progress]
        end = int(later[0]) if len(later) else len(xy) - 1
        if end < len(xy) - 1 and np.hypot(*(xy[end] - (x, y))) < STOP_REACHED_M:
            self.progress, self.piece_start = end, True
            return self.step(pose, plan, goal)
        window = xy[self.progress:min(self.progress + 60, end + 1)]
        self.progress += int(np.argmin(np.linalg.norm(window - (x, y), axis=1)))
        sign = float(d[min(self.progress, len(d) - 1)])
        heading = yaw if sign > 0 else wrap_angle(yaw + math.pi)
        if self.piece_start:  # a piece (a new plan, or after a stop point) starts with its heading
            err = wrap_angle(plan[min(self.progress, len(d) - 1), 2] - yaw)
            if abs(err) > p.corner_stop_rad or (self.turning and abs(err) > START_ALIGNED_RAD):
                self.turning = True
                return self._limited(0.0, self._guard_turn(self._turn_rate(err)), "rotate")
            self.piece_start = self.turning = False
        lookahead = lookahead_distance(self.v, p)
        piece = xy[:end + 1]
        target = lookahead_point(piece, self.progress, lookahead)
        alpha = wrap_angle(math.atan2(target[1] - y, target[0] - x) - heading)
        if abs(alpha) > p.rotate_in_place_rad:
            return self._limited(0.0, self._guard_turn(self._turn_rate(alpha)), "rotate")
        ld = max(float(np.linalg.norm(target - (x, y))), 1e-3)
        curvature = 2.0 * math.sin(alpha) / ld
        v = curvature_constraint(p.cruise_speed_mps, curvature, p)
        if plan.shape[1] > 3:
            ahead = plan[self.progress:self.progress + max(2, int(lookahead / 0.05)), 3]
            v = proximity_constraint(v, float(ahead.min()), p)
        remaining = float(np.linalg.norm(np.diff(piece[self.progress:], axis=0), axis=1).sum())
        remaining += float(np.linalg.norm(piece[self.progress] - (x, y)))
        if end == len(xy) - 1:
            remaining = max(min(remaining, dist_goal + 0.1), dist_goal)
        v = approach_velocity_scaling(v, remaining, self.robot.max_linear_decel_mps2, p)
        guard = self._guard_speed(sign * curvature, sign)
        v = min(v, guard)
        return self._limited(sign * v, sign * v * curvature, "track", guard)

    def _adopt(self, plan: np.ndarray) -> None:
        key = (len(plan), float(plan[-1, 0]), float(plan[-1, 1]), float(plan[0, 0]), float(plan[0, 1]))
        if key != self.plan_id:
            self.plan_id, self.progress = key, 0
            self.piece_start, self.turning = True, False
            self.directions = travel_directions(plan)
            self.stops = stop_points(plan, self.directions, self.params.corner_stop_rad)

    def _on_last_piece(self) -> bool:
        """No stop point left between the progress point and the end of the plan (or no plan)."""
        return not bool((self.stops > self.progress).any())

    def brake(self) -> Command:
        """Decelerate to a stop within the limits (no usable estimate this tick)."""
        return self._limited(0.0, 0.0, "idle")

    def _guard_speed(self, curvature: float, sign: float) -> float:
        """Speed cap [m/s] from the obstacles on the arc ahead (behind, when reversing)."""
        p, r = self.params, self.robot
        pts = self.obstacles if sign > 0 else self.obstacles * (-1.0, 1.0)
        free = free_arc_length(pts, curvature if sign > 0 else -curvature, p.guard_horizon_m,
                               r.length_m, r.width_m, p.guard_margin_m)
        if free >= p.guard_horizon_m:
            return math.inf
        return math.sqrt(2 * r.max_linear_decel_mps2 * max(free - p.guard_stop_gap_m, 0.0))

    def _guard_turn(self, w: float) -> float:
        """0 instead of w when turning on the spot by up to TURN_GUARD_RAD would sweep the
        footprint (grown by half the guard margin) into an obstacle point; w otherwise."""
        if w == 0.0 or not len(self.obstacles):
            return w
        r, p = self.robot, self.params
        pts = self.obstacles[np.einsum("ij,ij->i", self.obstacles, self.obstacles)
                             < (r.circumscribed_radius_m + p.guard_margin_m) ** 2]
        for th in np.arange(0.05, TURN_GUARD_RAD + 1e-9, 0.05) * math.copysign(1.0, w):
            c, s = math.cos(th), math.sin(th)
            local = np.column_stack((c * pts[:, 0] + s * pts[:, 1], -s * pts[:, 0] + c * pts[:, 1]))
            if points_in_rectangle(local, r.length_m, r.width_m, p.guard_margin_m / 2).any():
                return 0.0
        return w

    def _turn_rate(self, err: float) -> float:
        w = self.params.heading_gain * err
        # slow enough to stop on the target heading within the angular acceleration limit
        w_stop = math.sqrt(2 * 0.5 * self.robot.max_angular_accel_radps2 * abs(err))
        return math.copysign(min(abs(w), w_stop, self.robot.max_angular_speed_radps), err)

    def _limited(self, v: float, w: float, mode: str, guard: float = math.inf) -> Command:
        r = self.robot
        v = float(np.clip(v, -r.max_linear_speed_mps, r.max_linear_speed_mps))
        w = float(np.clip(w, -r.max_angular_speed_radps, r.max_angular_speed_radps))
        dv = r.max_linear_accel_mps2 * DT_S
        dw = r.max_angular_accel_radps2 * DT_S
        self.v += float(np.clip(v - self.v, -dv, dv))
        self.w += float(np.clip(w - self.w, -dw, dw))
        return Command(self.v, self.w, mode, guard)


def scan_points_base(ranges: np.ndarray, angle_min: float, angle_increment: float, range_min: float,
                     range_max: float, base_from_lidar_xy: tuple[float, float]) -> np.ndarray:
    """(N, 2) base-frame end points [m] of the valid returns of a planar scan (lidar yaw = base yaw)."""
    r = np.asarray(ranges, dtype=float)
    a = angle_min + angle_increment * np.arange(len(r))
    ok = np.isfinite(r) & (r > range_min) & (r < range_max)
    return np.column_stack((base_from_lidar_xy[0] + r[ok] * np.cos(a[ok]),
                            base_from_lidar_xy[1] + r[ok] * np.sin(a[ok])))


# ---- shell --------------------------------------------------------------------------------------
class Shell:
    def __init__(self, ctx):
        self.ctx = ctx
        sc = ctx.scenario
        self.core = ControllerCore(sc.controller, sc.robot)
        self.estimate = f"estimate/{ctx.args.drive_with}"
        self.drive = DriveInputs(sc, self.estimate)
        self.plan: np.ndarray | None = None
        self._plan_poses: list | None = None  # the poses of the Path self.plan was read from
        self.announced = False
        self.announced_goal = 0  # the goal index last announced with a `waypoint` event
        self.mount = sc.sensors.lidar2d.mount_xyz_m[:2]
        self.z_band = (FLOOR_Z_M, sc.robot.height_m + 0.05)  # 3D returns the robot can hit
        self.scan_pts = np.zeros((0, 2))
        ctx.stats.update(guard_ticks=0)

    def on_tick(self, tick: int, inputs: dict):
        from zenav.common.protocol import messages
        from zenav.common.protocol.clock import tick_to_ns
        from zenav.common.errors import MessageRejected

        ns = tick_to_ns(tick)
        try:
            pose, goal = self.drive.update(tick, inputs)
            msg = inputs.get("plan")
            if msg is not None and msg.poses is not self._plan_poses:
                # a plan sent again arrives re-stamped with the very same poses (node.Inbox)
                self.plan = np.column_stack((messages.path_xyyaw(msg), messages.path_z(msg)))
                self._plan_poses = msg.poses
            self._obstacles(inputs)
        except MessageRejected as exc:
            self.ctx.drops.drop("inputs", str(exc))
            pose = None
        if pose is None:
            cmd = self.core.brake()
        else:
            cmd = self.core.step(pose, self.plan, goal)
        if cmd.mode == "track" and cmd.guard_mps < self.ctx.scenario.controller.cruise_speed_mps:
            self.ctx.stats["guard_ticks"] += 1
        if tick % LIVE_EVERY_TICKS == 0:
            self.ctx.rerun.scalars("metrics/cmd_vel", [cmd.v, cmd.w])
        out = [("cmd_vel", messages.twist_stamped(ns, cmd.v, cmd.w))]
        if self.drive.goals.index > self.announced_goal:
            self.announced_goal = self.drive.goals.index
            self.ctx.log.info("on to goal %d of %d at t=%.2f s", self.drive.goals.index + 1, len(self.drive.goals.goals),
                              tick * DT_S)
            out.append(("events", messages.event("waypoint", ns, "controller", index=self.drive.goals.index,
                                                 x=goal[0], y=goal[1])))
        if cmd.mode == "arrived" and not self.announced:
            self.announced = True
            self.ctx.log.info("arrived at the goal (estimate) at t=%.2f s", tick * DT_S)
            out.append(("events", messages.event("arrived", ns, "controller",
                                                 x=pose[0], y=pose[1], yaw=pose[2])))
        return out

    def _obstacles(self, inputs: dict) -> None:
        from zenav.common.protocol import messages

        scan = inputs.get("scan")
        if scan is None:
            return
        pts = [scan_points_base(np.asarray(scan.ranges), scan.angle_min, scan.angle_increment,
                                scan.range_min, scan.range_max, self.mount)]
        cloud = inputs.get("points")
        if cloud is not None:
            xyz = messages.point_cloud_xyz(cloud)
            keep = (xyz[:, 2] >= self.z_band[0]) & (xyz[:, 2] <= self.z_band[1])
            pts.append(xyz[keep, :2])
        self.core.set_obstacles(np.vstack(pts))


def main(argv=None) -> int:
    from zenav.common.runtime.node import run_process

    return run_process("controller", __doc__, Shell, argv)

