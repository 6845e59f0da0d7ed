"""controller: pure pursuit along the plan with rotate-in-place, within the study's limits.

Subscribes: clock, estimate/<drive-with> (60 Hz), plan (10 Hz), goal_pose (latched).
Publishes: cmd_vel (TwistStamped) at every tick; events {"kind": "arrived"} once, when the estimate
is within goal_tolerance_m and goal_yaw_tolerance_rad of the goal and the robot is stopped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.clock import DT_S
from common.geometry import wrap_angle
from common.scenario import ControllerParams, RobotParams

MIN_TURN_RADIUS_FULL_SPEED_M = 1.0  # [m] tighter curves than this get proportionally slower
MIN_SPEED_MPS = 0.05  # [m/s] floor of the regulated speed while still driving


# ---- core ---------------------------------------------------------------------------------------
@dataclass
class Command:
    v: float  # [m/s]
    w: float  # [rad/s]
    mode: str  # "idle", "rotate", "track", "align", "arrived"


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


class ControllerCore:
    def __init__(self, params: ControllerParams, robot: RobotParams):
        self.params, self.robot = params, robot
        self.v = 0.0
        self.w = 0.0
        self.progress = 0  # index of the closest plan point; only moves forward along one plan
        self.plan_id = None
        self.arrived = False
        self.aligning = False

    def step(self, pose: tuple[float, float, float], plan: np.ndarray | None,
             goal: tuple[float, float, float]) -> Command:
        """One tick: pose (x, y, yaw) of the estimate, plan (N, 3) or None, goal (x, y, yaw)."""
        p = self.params
        x, y, yaw = pose
        dist_goal = math.hypot(goal[0] - x, goal[1] - y)
        if self.arrived:
            return self._limited(0.0, 0.0, "arrived")
        if dist_goal < p.goal_tolerance_m or (self.aligning and dist_goal < 3 * p.goal_tolerance_m):
            self.aligning = True
            err = wrap_angle(goal[2] - yaw)
            if abs(err) < p.goal_yaw_tolerance_rad and abs(self.v) < 0.02 and abs(self.w) < 0.05:
                self.arrived = True
                return self._limited(0.0, 0.0, "arrived")
            return self._limited(0.0, self._turn_rate(err), "align")
        if plan is None or len(plan) < 2:
            return self._limited(0.0, 0.0, "idle")
        key = (len(plan), float(plan[-1, 0]), float(plan[-1, 1]), float(plan[0, 0]))
        if key != self.plan_id:
            self.plan_id, self.progress = key, 0
        xy = plan[:, :2]
        window = xy[self.progress:self.progress + 60]
        self.progress += int(np.argmin(np.linalg.norm(window - (x, y), axis=1)))
        lookahead = p.lookahead_m + abs(self.v) * p.lookahead_time_s
        target = lookahead_point(xy, self.progress, lookahead)
        if np.linalg.norm(xy[-1] - (x, y)) < lookahead:
            target = xy[-1]
        alpha = wrap_angle(math.atan2(target[1] - y, target[0] - x) - yaw)
        if abs(alpha) > p.rotate_in_place_rad:
            return self._limited(0.0, self._turn_rate(alpha), "rotate")
        ld = max(float(np.linalg.norm(target - (x, y))), 1e-3)
        curvature = 2.0 * math.sin(alpha) / ld
        v = p.cruise_speed_mps
        if abs(curvature) > 1.0 / MIN_TURN_RADIUS_FULL_SPEED_M:  # regulated on tight curves
            v *= 1.0 / (MIN_TURN_RADIUS_FULL_SPEED_M * abs(curvature))
        # approach: stop at the goal within the deceleration limit, with margin
        v = min(v, math.sqrt(2 * 0.5 * self.robot.max_linear_decel_mps2 * max(dist_goal - 0.01, 0.0)))
        v = max(v, MIN_SPEED_MPS)
        return self._limited(v, v * curvature, "track")

    def brake(self) -> Command:
        """Decelerate to a stop within the limits (no usable estimate this tick)."""
        return self._limited(0.0, 0.0, "idle")

    def _turn_rate(self, err: float) -> float:
        w = self.params.heading_gain * err
        # slow enough to stop on the target heading within the angular acceleration limit
        w_stop = math.sqrt(2 * 0.5 * self.robot.max_angular_accel_radps2 * abs(err))
        return math.copysign(min(abs(w), w_stop, self.robot.max_angular_speed_radps), err)

    def _limited(self, v: float, w: float, mode: str) -> Command:
        r = self.robot
        v = float(np.clip(v, -r.max_linear_speed_mps, r.max_linear_speed_mps))
        w = float(np.clip(w, -r.max_angular_speed_radps, r.max_angular_speed_radps))
        dv = r.max_linear_accel_mps2 * DT_S
        dw = r.max_angular_accel_radps2 * DT_S
        self.v += float(np.clip(v - self.v, -dv, dv))
        self.w += float(np.clip(w - self.w, -dw, dw))
        return Command(self.v, self.w, mode)


# ---- shell --------------------------------------------------------------------------------------
class Shell:
    def __init__(self, ctx):
        self.ctx = ctx
        self.core = ControllerCore(ctx.scenario.controller, ctx.scenario.robot)
        self.estimate = f"estimate/{ctx.args.drive_with}"
        self.plan: np.ndarray | None = None
        self.announced = False

    def on_tick(self, tick: int, inputs: dict):
        from common import messages
        from common.clock import tick_to_ns
        from common.errors import MessageRejected

        ns = tick_to_ns(tick)
        try:
            pose = tuple(messages.odometry_state(inputs[self.estimate])[:3])
            goal = tuple(messages.pose_xyyaw(inputs["goal_pose"].pose))
            if inputs.get("plan") is not None:
                self.plan = messages.path_xyyaw(inputs["plan"])
        except MessageRejected as exc:
            self.ctx.drops.drop("inputs", str(exc))
            pose = None
        if pose is None:
            cmd = self.core.brake()
        else:
            cmd = self.core.step(pose, self.plan, goal)
        self.ctx.rerun.scalars("metrics/cmd_vel", [cmd.v, cmd.w])
        out = [("cmd_vel", messages.twist_stamped(ns, cmd.v, cmd.w))]
        if cmd.mode == "arrived" and not self.announced:
            self.announced = True
            self.ctx.log.info("arrived at the goal (estimate) at t=%.2f s", tick * DT_S)
            out.append(("events", messages.event("arrived", ns, "controller",
                                                 x=pose[0], y=pose[1], yaw=pose[2])))
        return out


def main(argv=None) -> int:
    from common.node import run_process

    return run_process("controller", __doc__, Shell, argv)


if __name__ == "__main__":
    raise SystemExit(main())
