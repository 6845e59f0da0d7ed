"""planner: OMPL paths from the current estimate to the goal over the costmap.

Subscribes: clock, costmap (10 Hz), estimate/<drive-with>, goal_pose (latched).
Publishes at every costmap tick (10 Hz): plan (nav_msgs/Path, the current plan; the same path until
it replans, empty while there is none). Replans when there is no plan, the goal changed, the new
costmap makes the rest of the plan collide, or the robot is off the plan by more than
`REPLAN_OFF_PLAN_M`; the old plan is kept until a new one exists.

A state is valid when the costmap cost under it is below the cost of a cell one circumscribed
radius plus `clearance_m` from the nearest obstacle: the whole footprint, at any heading, stays
clear, so the robot may turn on the spot anywhere on the path (the Nova Carter's minimum turning
radius is 0 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import point_to_polyline_distance
from common.grid import INSCRIBED, UNKNOWN, GridSpec, costmap_threshold
from common.scenario import MapperParams, PlannerParams, RobotParams

REPLAN_OFF_PLAN_M = 0.5  # [m] the robot this far from its plan gets a new one
START_RELAX_M = 0.5  # [m] near the start (and goal) only lethal/inscribed cells are refused


# ---- core ---------------------------------------------------------------------------------------
@dataclass
class PlanResult:
    path: np.ndarray | None  # (N, 3) x [m], y [m], yaw [rad]
    status: str  # "ok", "kept", "replanned", "failed"
    reason: str = ""


def densify(points: np.ndarray, spacing_m: float, goal_yaw: float) -> np.ndarray:
    """(M, 2) polyline -> (N, 3) poses every <= spacing_m, yaw along each segment, goal yaw last."""
    out = [points[:1]]
    for a, b in zip(points[:-1], points[1:]):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing_m)))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    xy = np.vstack(out)
    seg = np.diff(xy, axis=0)
    yaw = np.arctan2(seg[:, 1], seg[:, 0]) if len(seg) else np.zeros(0)
    yaw = np.append(yaw, goal_yaw)
    return np.column_stack((xy, yaw))


class PlannerCore:
    def __init__(self, params: PlannerParams, robot: RobotParams, mapper: MapperParams, seed: int):
        from ompl import util as ou

        ou.setLogLevel(ou.LogLevel.LOG_WARN)
        ou.RNG.setSeed(max(1, seed))  # OMPL's sampler: the same seed gives the same plans
        self.params = params
        self.threshold = costmap_threshold(robot.circumscribed_radius_m + params.clearance_m,
                                           robot.inscribed_radius_m, mapper.cost_scaling)
        self.path: np.ndarray | None = None
        self.goal: tuple[float, float, float] | None = None
        self.plans = 0
        self.failures = 0

    def blocked(self, cost: np.ndarray, grid: GridSpec, xy: np.ndarray) -> np.ndarray:
        cells = grid.to_cell(xy)
        inside = grid.inside(cells[:, 0], cells[:, 1])
        c = np.full(len(xy), 127, dtype=np.int16)
        c[inside] = cost[cells[inside, 1], cells[inside, 0]]
        return (c >= self.threshold) & (c != UNKNOWN)

    def update(self, cost: np.ndarray, grid: GridSpec, pose: tuple[float, float, float],
               goal: tuple[float, float, float]) -> PlanResult:
        reason = ""
        if self.path is None:
            reason = "no plan"
        elif goal != self.goal:
            reason = "new goal"
        else:
            rest = self._remaining(pose)
            if point_to_polyline_distance(np.array([pose[:2]]), self.path[:, :2])[0] > REPLAN_OFF_PLAN_M:
                reason = "off the plan"
            elif self.blocked(cost, grid, rest[:, :2]).any():
                reason = "plan blocked"
        if not reason:
            return PlanResult(self.path, "ok")
        path = plan_path(cost, grid, pose, goal, self.threshold, self.params)
        self.plans += 1
        if path is None:
            self.failures += 1
            return PlanResult(self.path, "failed", reason)
        self.path, self.goal = path, goal
        return PlanResult(path, "replanned", reason)

    def _remaining(self, pose) -> np.ndarray:
        d = np.linalg.norm(self.path[:, :2] - np.asarray(pose[:2]), axis=1)
        return self.path[int(np.argmin(d)):]


def plan_path(cost: np.ndarray, grid: GridSpec, start, goal, threshold: int,
              params: PlannerParams) -> np.ndarray | None:
    """One OMPL query over the costmap in R^2; (N, 3) poses or None. OMPL objects stay local."""
    from ompl import base as ob
    from ompl import geometric as og

    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    lo, hi = grid.origin_xy, (grid.origin_xy[0] + grid.width * grid.resolution_m,
                              grid.origin_xy[1] + grid.height * grid.resolution_m)
    bounds.setLow(0, lo[0])
    bounds.setLow(1, lo[1])
    bounds.setHigh(0, hi[0])
    bounds.setHigh(1, hi[1])
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    res, ox, oy, w, h = grid.resolution_m, grid.origin_xy[0], grid.origin_xy[1], grid.width, grid.height
    sx, sy, gx, gy = float(start[0]), float(start[1]), float(goal[0]), float(goal[1])
    relax2 = START_RELAX_M**2

    def valid(s) -> bool:
        x, y = s[0], s[1]
        col, row = int((x - ox) / res), int((y - oy) / res)
        if not (0 <= col < w and 0 <= row < h):
            return False
        c = int(cost[row, col])
        if c == UNKNOWN or c < threshold:
            return True
        near_end = (x - sx) ** 2 + (y - sy) ** 2 < relax2 or (x - gx) ** 2 + (y - gy) ** 2 < relax2
        return bool(near_end and c < INSCRIBED)

    setup.setStateValidityChecker(valid)
    si = setup.getSpaceInformation()
    si.setStateValidityCheckingResolution(max(0.002, 0.5 * res / max(hi[0] - lo[0], hi[1] - lo[1])))
    a, b = space.allocState(), space.allocState()
    a[0], a[1], b[0], b[1] = sx, sy, gx, gy
    setup.setStartAndGoalStates(a, b, 0.05)
    planner = {"rrtconnect": og.RRTConnect, "rrtstar": og.RRTstar, "bitstar": og.BITstar}[params.planner]
    setup.setPlanner(planner(si))
    if params.planner != "rrtconnect":
        setup.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    out = None
    if valid(a) and valid(b):
        status = setup.solve(params.solve_time_s)
        if str(status) == "Exact solution":
            path = setup.getSolutionPath()
            if params.simplify:
                og.PathSimplifier(si).simplifyMax(path)
            pts = np.array([[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())])
            out = densify(pts, params.waypoint_spacing_m, goal[2])
    setup.setStateValidityChecker(lambda s: True)  # drop the closure's captures (nanobind leaks)
    return out


# ---- shell --------------------------------------------------------------------------------------
class Shell:
    def __init__(self, ctx):
        sc = ctx.scenario
        self.ctx = ctx
        self.core = PlannerCore(sc.planner, sc.robot, sc.mapper, sc.seed)
        self.estimate = f"estimate/{ctx.args.drive_with}"

    def on_tick(self, tick: int, inputs: dict):
        from common import messages
        from common.clock import tick_to_ns
        from common.errors import MessageRejected

        try:
            pose = tuple(messages.odometry_state(inputs[self.estimate])[:3])
            goal = tuple(messages.pose_xyyaw(inputs["goal_pose"].pose))
            cost = messages.grid_array(inputs["costmap"])
        except MessageRejected as exc:
            self.ctx.drops.drop("inputs", str(exc))
            return []
        result = self.core.update(cost, GridSpec.of_message(inputs["costmap"]), pose, goal)
        if result.status != "ok":
            line = f"{result.status}: {result.reason}"
            (self.ctx.log.warning if result.status == "failed" else self.ctx.log.info)(line)
            self.ctx.rerun.text("logs/planner", line, "WARN" if result.status == "failed" else "INFO")
            if result.path is not None and result.status == "replanned":
                xyz = np.column_stack((result.path[:, :2], np.full(len(result.path), 0.02)))
                self.ctx.rerun.path("world/plan", xyz)
        path = result.path if result.path is not None else np.zeros((0, 3))
        return [("plan", messages.path(tick_to_ns(tick), path))]


def main(argv=None) -> int:
    from common.node import run_process

    return run_process("planner", __doc__, Shell, argv)


if __name__ == "__main__":
    raise SystemExit(main())
