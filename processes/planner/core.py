"""The planner's core: when to replan, and the query that makes a plan.

PlannerCore keeps the current plan and its clearance pose by pose, brought up to date from the
cells that turned lethal on each new costmap; it replans when there is no plan, the goal changed,
the rest of the plan came within `blocked_clearance_m` of a lethal cell, or the estimate is more
than `replan_off_plan_m` off it. A robot on the move keeps the stretch it cannot stop before.
plan_path asks for `preferred_clearance_m` first and falls back to `clearance_m`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from zenav.common.footprint import GridFootprint, clearances_to_cells, distance_field
from zenav.common.geometry import point_to_polyline_distance
from zenav.common.grid import LETHAL, GridSpec
from zenav.common.protocol.clock import DT_S
from zenav.common.protocol.topics import PLAN_LAG
from zenav.common.scenario.params import PlannerParams, RobotParams
from zenav.processes.planner.astar import astar
from zenav.processes.planner.ompl_query import ompl_plan
from zenav.processes.planner.paths import END_RELAX_M, drivable

# [s] the plan reaches the controller PLAN_LAG ticks late, and the robot reacts within 0.1 s more
COMMIT_TIME_S = PLAN_LAG * DT_S + 0.1
COMMIT_MARGIN_M = 0.1  # [m]


@dataclass
class PlanResult:
    path: np.ndarray | None  # (N, 4) x [m], y [m], yaw [rad], clearance [m]
    status: str  # "ok", "replanned", "failed"
    reason: str = ""
    info: dict = field(default_factory=dict)  # of the query made this tick: checks, clearance asked


class PlannerCore:
    def __init__(self, params: PlannerParams, robot: RobotParams):
        self.params, self.robot = params, robot
        self.path: np.ndarray | None = None
        self.goal: tuple[float, float, float] | None = None
        self.plans = 0
        self.failures = 0
        # the plan's clearance pose by pose on the costmap of the last update, kept up to date
        # from the cells that turned lethal since (a lower bound: cells that cleared are ignored)
        self.clear: np.ndarray | None = None
        self._lethal: np.ndarray | None = None
        self._grid: GridSpec | None = None
        self.fields = 0  # whole-map distance fields computed (replans and map changes of shape)

    def footprint(self, cost: np.ndarray, grid: GridSpec) -> GridFootprint:
        self.fields += 1
        return GridFootprint(distance_field(cost, grid.resolution_m), grid, self.robot.length_m,
                             self.robot.width_m)

    def _track(self, cost: np.ndarray, grid: GridSpec) -> None:
        """Bring `clear` up to date with this costmap: on the same grid, only the cells that turned
        lethal since the last update are measured against the plan (a few, instead of a whole-map
        distance field); cells that cleared leave it a lower bound, so a plan can be called blocked
        too early (it is then re-planned on the exact field), never too late."""
        lethal = cost == LETHAL
        if self.path is not None:
            if self._grid != grid:  # another grid: the plan is measured afresh
                self.clear = self.footprint(cost, grid).clearances(self.path[:, :3])
            else:
                rows, cols = np.nonzero(lethal & ~self._lethal)
                if len(rows):
                    near = clearances_to_cells(self.path[:, :3], np.column_stack((cols, rows)), grid,
                                               self.robot.length_m, self.robot.width_m)
                    self.clear = np.minimum(self.clear, near)
        self._lethal, self._grid = lethal, grid

    def update(self, cost: np.ndarray, grid: GridSpec, pose: tuple[float, float, float],
               goal: tuple[float, float, float], v: float = 0.0) -> PlanResult:
        """One plan tick: cost (H, W) int8 costmap, pose and goal (x, y, yaw), speed v [m/s]."""
        self._track(cost, grid)
        i = 0  # the plan's pose nearest the robot: the committed stretch starts there
        if self.path is not None:
            i = int(np.argmin(np.linalg.norm(self.path[:, :2] - np.asarray(pose[:2]), axis=1)))
        reason = self._replan_reason(pose, goal, i)
        if not reason:
            return PlanResult(self.path, "ok")
        fp = self.footprint(cost, grid)
        head = self._committed(fp, i, v) if reason in ("plan blocked", "new goal") else None
        start = pose if head is None else tuple(head[-1, :3])
        path, info = plan_path(fp, start, goal, self.params)
        if path is None and head is not None:  # the kept stretch may be what fails: plan from the pose
            head = None
            path, info = plan_path(fp, pose, goal, self.params)
        self.plans += 1
        if path is None:
            self.failures += 1
            return PlanResult(self.path, "failed", reason, info)
        if head is not None:
            path = np.vstack((head[:-1], path))
        self.path, self.goal = path, goal
        self.clear = path[:, 3].copy()
        return PlanResult(path, "replanned", reason, info)

    def _replan_reason(self, pose, goal, i: int) -> str:
        """Why the plan must be replaced, "" when it is kept; i: the plan's pose nearest the robot."""
        if self.path is None:
            return "no plan"
        if goal != self.goal:
            return "new goal"
        if point_to_polyline_distance(np.array([pose[:2]]), self.path[:, :2])[0] > self.params.replan_off_plan_m:
            return "off the plan"
        rest = self.path[i:, :3]
        far = np.linalg.norm(rest[:, :2] - rest[-1, :2], axis=1) > END_RELAX_M
        if (self.clear[i:][far] < self.params.blocked_clearance_m).any():
            return "plan blocked"
        return ""

    def _committed(self, fp: GridFootprint, i: int, v: float) -> np.ndarray | None:
        """The stretch of the current plan from index i that the robot, at speed v, drives anyway
        before it could stop (braking at half the limit, plus the plan's PLAN_LAG-tick delivery and a
        margin); None when standing still or when that stretch is no longer clear."""
        if self.path is None or abs(v) < 0.05:
            return None
        reach = v * v / self.robot.max_linear_decel_mps2 + abs(v) * COMMIT_TIME_S + COMMIT_MARGIN_M
        xy = self.path[i:, :2]
        along = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))))
        k = int(np.searchsorted(along, reach))
        if k >= len(xy) - 1:
            return None
        head = self.path[i:i + k + 1].copy()
        head[:, 3] = fp.clearances(head[:, :3])
        return head if head[:, 3].min() >= self.params.blocked_clearance_m else None


def plan_path(fp: GridFootprint, start, goal, params: PlannerParams) -> tuple[np.ndarray | None, dict]:
    """Preferred clearance first, then the minimum: (N, 4) poses with clearance, or None; info."""
    info: dict = {"checks": 0}
    for need in (params.preferred_clearance_m, params.clearance_m):
        if params.planner == "astar":
            xy = astar(fp, start, goal, need)
            path = None if xy is None else drivable(fp, xy, start, goal, params, need)
        else:
            path = ompl_plan(fp, start, goal, params, need, info)
        if path is not None:
            info["clearance_asked_m"] = need
            return path, info
    return None, info
