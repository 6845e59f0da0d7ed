"""controller: regulated pure pursuit along the plan (Nav2's RPP) with a collision guard.

Subscribes: clock, the drive mode's estimate (60 Hz; estimate/ekf for `ekf+map`), plan (10 Hz, 6
ticks old, PLAN_LAG; pose z = clearance [m]), goal_pose (latched), scan (10 Hz) and, when a 3D LiDAR is
fitted, points (10 Hz, base_link frame); in a "+map" mode map_odom (10 Hz, 3 ticks old), and the
estimate is driven by in the map frame, else by itself, blind (common/drive_pose.py).
Goals: goal_pose only starts the run; the goal driven to is the scenario's goals in order,
advanced on plan ticks from the drive estimate (common/goals.py GoalSequence), so planner and
controller switch at the same tick.
Publishes: cmd_vel (TwistStamped) at every tick; events {"kind": "waypoint"} when it goes on to the
next goal, and {"kind": "arrived"} once, when the estimate is within goal_tolerance_m and
goal_yaw_tolerance_rad of the goal and the robot is stopped.

The command is core.py's: the regulation rules of regulation.py (lookahead, curvature, proximity,
approach, acceleration limits) along the pieces of the plan (path.py), capped by the collision
guard on the scan and 3D returns (guard.py).
"""

from __future__ import annotations

import numpy as np

from zenav.common.drive_pose import DriveInputs
from zenav.common.errors import MessageRejected
from zenav.common.protocol import messages
from zenav.common.protocol.clock import DT_S, tick_to_ns
from zenav.common.protocol.topics import live_log_due
from zenav.common.runtime.loop import run_process
from zenav.processes.controller.core import ControllerCore
from zenav.processes.controller.guard import FLOOR_Z_M, points_in_height_band, scan_points_base


class Shell:
    def __init__(self, ctx):
        self.ctx = ctx
        sc = ctx.scenario
        self.core = ControllerCore(sc.controller, sc.robot)
        self.drive = DriveInputs(sc, ctx.args.drive_with)
        self.plan: np.ndarray | None = None
        self._plan_poses: list | None = None  # the poses of the Path self.plan was read from
        self.announced = False
        self.announced_goal = 0  # the goal index last announced with a `waypoint` event
        self.mount = sc.sensors.lidar2d.mount_xyz_m[:2]
        self.z_band = (FLOOR_Z_M, sc.robot.height_m + 0.05)  # 3D returns the robot can hit
        ctx.stats.update(guard_ticks=0)

    def on_tick(self, tick: int, inputs: dict):
        ns = tick_to_ns(tick)
        goal = None  # unknown when the drive inputs are rejected; no goal event is due then
        try:
            pose, goal = self.drive.update(tick, inputs)
            msg = inputs.get("plan")
            if msg is not None and msg.poses is not self._plan_poses:
                # a plan sent again arrives re-stamped with the very same poses (zenav.common.runtime.inbox)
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
        if live_log_due(tick):
            self.ctx.rerun.scalars("metrics/cmd_vel", [cmd.v, cmd.w])
            if pose is not None:
                self.ctx.rerun.trail("drive", pose[0], pose[1])
        return [("cmd_vel", messages.twist_stamped(ns, cmd.v, cmd.w)), *self._events(tick, ns, cmd, pose, goal)]

    def _events(self, tick: int, ns: int, cmd, pose, goal) -> list:
        """A `waypoint` event when the goal index moved on; `arrived` the first time the core says so."""
        out = []
        goals = self.drive.goals
        if goals.index > self.announced_goal:
            self.announced_goal = goals.index
            self.ctx.log.info("on to goal %d of %d at t=%.2f s", goals.index + 1, len(goals.goals), tick * DT_S)
            out.append(("events", messages.event("waypoint", ns, "controller", index=goals.index,
                                                 x=goal[0], y=goal[1])))
        if cmd.mode == "arrived" and not self.announced:
            self.announced = True
            self.ctx.log.info("arrived at the goal (estimate) at t=%.2f s", tick * DT_S)
            out.append(("events", messages.event("arrived", ns, "controller",
                                                 x=pose[0], y=pose[1], yaw=pose[2])))
        return out

    def _obstacles(self, inputs: dict) -> None:
        scan = inputs.get("scan")
        if scan is None:
            return
        pts = [scan_points_base(np.asarray(scan.ranges), scan.angle_min, scan.angle_increment,
                                scan.range_min, scan.range_max, self.mount)]
        cloud = inputs.get("points")
        if cloud is not None:
            pts.append(points_in_height_band(messages.point_cloud_xyz(cloud), *self.z_band))
        self.core.set_obstacles(np.vstack(pts))


def main(argv=None) -> int:
    return run_process("controller", __doc__, Shell, argv)
