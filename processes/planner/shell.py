"""planner: paths the robot can drive, from the current estimate to the goal, over the costmap.

Subscribes: clock, costmap (10 Hz, 3 ticks old), the drive mode's estimate (estimate/ekf for
`ekf+map`), goal_pose (latched) and, in a "+map" mode, map_odom (10 Hz, 3 ticks old); it plans from
the estimate itself (blind) or moved into the map frame by map_odom (common/drive_pose.py).
Goals: goal_pose only starts the run; the goal driven to is the scenario's goals in order,
advanced on plan ticks from the drive estimate (common/goals.py GoalSequence), so planner and
controller switch at the same tick.
Publishes at every plan tick (10 Hz): plan (nav_msgs/Path, the current plan; the same path until it
replans, empty while there is none). Each pose's position.z is the footprint's clearance [m] to the
nearest lethal cell of the costmap the plan was made on (common/footprint.py), not a height.

Validity: the robot's rectangle, rotated with the state's yaw, keeps `clearance_m` from every lethal
cell; unknown cells count as free (the map fills in as the robot drives; a plan that turns out
blocked is replaced). Each query first asks for `preferred_clearance_m`; the optimising planners
also minimise a cost that grows near obstacles (ompl_query.py ClearanceObjective).
Motion models (`planner.motion_model`): se2 (turns on the spot: a polyline driven with the heading
along each segment, checked pose by pose and turn by turn), reeds_shepp and dubins (OMPL's curves
with `turning_radius_m`). Planners: rrtconnect (the default), rrtstar, bitstar, informedrrtstar
(path length only), astar (the study's grid baseline, astar.py).
Determinism: OMPL's RNG is seeded from the scenario seed here, once, before the first query
(seed_ompl; the core takes no seed), and a query stops after `check_budget`
validity checks (rrtconnect: at its first solution), not after a time, so lockstep runs repeat.
When to replan, and the stretch a moving robot keeps: core.py.
"""

from __future__ import annotations

import time

import numpy as np
from ompl import util as ou

from zenav.common.drive_pose import DriveInputs
from zenav.common.errors import MessageRejected
from zenav.common.grid import GridSpec
from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.processes.planner.core import PlannerCore, PlanResult


class Shell:
    """run_process's planner: each plan tick, the drive pose, goal and costmap into PlannerCore,
    the current plan out."""

    def __init__(self, ctx):
        sc = ctx.scenario
        self.ctx = ctx
        seed_ompl(sc.seed)
        self.core = PlannerCore(sc.planner, sc.robot)
        self.drive = DriveInputs(sc, ctx.args.drive_with)
        self.estimate = self.drive.estimate
        self._sent: tuple = (None, [])  # the plan last sent and its PoseStamped list
        # queries: each query's tick, status and reason, so the summary can give every published
        # plan the reason it was made for (common/evaluation/metrics.py path_metrics)
        ctx.stats.update(planning_time_s=[], plan_checks=[], replan_reasons={}, queries=[], failures=0,
                         planner=sc.planner.planner, motion_model=sc.planner.motion_model)

    def on_tick(self, tick: int, inputs: dict):
        def current_plan():
            # the plan is due every planner tick (the controller waits for it), even when there is
            # nothing to plan with: a process that joined mid-run has no costmap from before it
            return [("plan", self._message(tick, self.core.path))]

        if "costmap" not in inputs:
            return current_plan()
        try:
            pose, goal = self.drive.update(tick, inputs)
            cost = messages.grid_array(inputs["costmap"])
        except MessageRejected as exc:
            self.ctx.drops.drop("inputs", str(exc))
            return current_plan()
        t0 = time.perf_counter()
        v = float(messages.odometry_state(inputs[self.estimate])[3])
        result = self.core.update(cost, GridSpec.of_message(inputs["costmap"]), pose, goal, v)
        if result.status != "ok":
            self._report(tick, result, time.perf_counter() - t0)
        return [("plan", self._message(tick, result.path))]

    def _report(self, tick: int, result: PlanResult, planning_time_s: float) -> None:
        """A query was made this tick: its stats, a log line, and the new plan in Rerun."""
        stats = self.ctx.stats
        stats["queries"].append({"tick": tick, "status": result.status, "reason": result.reason})
        stats["planning_time_s"].append(planning_time_s)
        stats["plan_checks"].append(result.info.get("checks", 0))
        stats["replan_reasons"][result.reason] = stats["replan_reasons"].get(result.reason, 0) + 1
        line = f"{result.status}: {result.reason} ({1e3 * stats['planning_time_s'][-1]:.0f} ms)"
        failed = result.status == "failed"
        stats["failures"] += int(failed)
        (self.ctx.log.warning if failed else self.ctx.log.info)(line)
        self.ctx.rerun.text("logs/planner", line, "WARN" if failed else "INFO")
        self.ctx.rerun.scalars("metrics/planner/query_time_s", [stats["planning_time_s"][-1]])
        if result.path is not None and not failed:
            xyz = np.column_stack((result.path[:, :2], np.full(len(result.path), 0.02)))
            self.ctx.rerun.path("world/plan", xyz)
            self.ctx.rerun.scalars("metrics/planner/plan_clearance_m", [float(result.path[:, 3].min())])

    def _message(self, tick: int, path: np.ndarray | None):
        """The Path of the current plan at `tick`: its poses are stamped with the tick the plan was
        made and built once, so a plan sent again differs only in the Path's own stamp (and the
        controller does not decode it again)."""
        if path is None:
            return messages.path_message(tick_to_ns(tick), [])
        if path is not self._sent[0]:
            self._sent = (path, messages.path_poses(tick_to_ns(tick), path))
        return messages.path_message(tick_to_ns(tick), self._sent[1])


def seed_ompl(seed: int) -> None:
    """Set OMPL's process-global state once, at start-up: warnings and errors only in the log, and
    the sampler seeded from the scenario seed (`seed`; OMPL takes no 0), so the same seed gives
    the same plans. OMPL honours a seed set before its first random number; a later one is logged
    as an error."""
    ou.setLogLevel(ou.LogLevel.LOG_WARN)
    ou.RNG.setSeed(max(1, seed))


def main(argv=None) -> int:
    from zenav.common.runtime.loop import run_process

    return run_process("planner", __doc__, Shell, argv)

