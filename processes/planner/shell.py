"""planner: paths the robot can drive, from the current estimate to the goal, over the costmap.

Subscribes: clock, costmap and map_odom (10 Hz, 3 ticks old), estimate/<drive-with>, goal_pose
(latched); it plans from the estimate moved into the map frame (common/drive_pose.py).
Goals: goal_pose only starts the run; the goal driven to is the scenario's goals in order,
advanced on plan ticks from the drive estimate (common/goals.py GoalSequence), so planner and
controller switch at the same tick.
Publishes at every plan tick (10 Hz): plan (nav_msgs/Path, the current plan; the same path until it
replans, empty while there is none). Each pose's position.z is the footprint's clearance [m] to the
nearest lethal cell of the costmap the plan was made on (common/footprint.py), not a height.

Validity: the robot's rectangle (0.730 x 0.499 m), rotated with the state's yaw, covered by three
discs looked up in the distance field of the costmap's lethal cells, keeps `clearance_m`. Unknown
cells count as free (the map fills in as the robot drives; a plan that turns out blocked is
replaced). Clearance is preferred, not only required: each query first asks for
`preferred_clearance_m` and only falls back to `clearance_m` when no such path is found; and the
optimising planners minimise a cost that grows near obstacles (ClearanceObjective: length times
1 + clearance_cost_weight exp(-(clearance - clearance_m) / clearance_cost_scale_m), not length alone).
The OMPL 2.0.1 bindings dispatch a Python motionCost of a plain OptimizationObjective subclass,
though not StateCostIntegralObjective's stateCost.

Motion models (`planner.motion_model`): se2 (the Nova Carter turns on the spot: the plan is a
polyline driven with the heading along each segment and turns on the spot at its corners, start
and end; that drive is checked again, pose by pose and turn by turn, before it is accepted),
reeds_shepp and dubins (OMPL's curves with `turning_radius_m`; reeds_shepp reverses at cusps).
Planners: rrtconnect (the default: first solution, clearance from the two-tier ask above), rrtstar
and bitstar (optimising ClearanceObjective, or path length with clearance_cost_weight = 0),
informedrrtstar (path length: its informed sampling needs a cost-to-go heuristic), astar (the
study's grid A*, a baseline). On `default`, RRT* with the objective keeps more room (5th-percentile
clearance 0.50 vs 0.47 m; worst of 20 seeded pairs 0.20 vs 0.16 m) for 60 instead of 15-25 ms a
query; it is not the default because its routes view the shelves' faces more at grazing angles and
the map's IoU against ground truth measured 0.88 instead of 0.92. Both shortcut their se2 polylines by string pulling.

Determinism: OMPL's RNG is seeded from the scenario seed; a query stops at its first solution
(rrtconnect) or after `check_budget` validity checks (all planners; the optimising ones spend it
all), not after a time, so lockstep runs repeat. `solve_time_s` is a safety cap on the query's
CPU time (the planning thread's, so a loaded machine does not cut a query short; a wall-clock cap
did, and lockstep runs beside other runs then differed).

Replans when there is no plan, the goal changed, the rest of the plan is within
`blocked_clearance_m` of a lethal cell on the new costmap, or the estimate is more than
`replan_off_plan_m` off the plan; the old plan is kept until a new one exists. A robot on the move
keeps the stretch of the old plan it cannot stop before (blocked or new goal): the new plan starts
where that stretch ends, so a replan never asks for a turn the robot is too fast to make.
"""

from __future__ import annotations

import functools
import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from zenav.common.footprint import GridFootprint, clearances_to_cells, distance_field
from zenav.common.geometry import point_to_polyline_distance, wrap_angle
from zenav.common.drive_pose import DriveInputs
from zenav.common.grid import LETHAL, GridSpec
from zenav.common.scenario.params import PlannerParams, RobotParams

END_RELAX_M = 0.5  # [m] within this of the start (or goal) a state only has to be collision-free
END_MIN_CLEARANCE_M = 0.02  # [m] what "collision-free" keeps near the ends
END_SLACK_M = 0.02  # [m] near an end closer than that, states may be this much closer than the end
COMMIT_TIME_S = 0.15  # [s] the plan reaches the controller 3 ticks late, and the robot reacts
COMMIT_MARGIN_M = 0.1  # [m]
_SEEDED = False  # OMPL's global seed can only be set before its first random number


# ---- core ---------------------------------------------------------------------------------------
@dataclass
class PlanResult:
    path: np.ndarray | None  # (N, 4) x [m], y [m], yaw [rad], clearance [m]
    status: str  # "ok", "replanned", "failed"
    reason: str = ""
    info: dict = field(default_factory=dict)  # of the query made this tick: checks, clearance asked


def tangent_yaws(xy: np.ndarray, start_yaw: float, goal_yaw: float) -> np.ndarray:
    """Heading along an (N, 2) polyline: each point's yaw is that of the segment leaving it, the
    last point's that of the segment into it; a one-point path takes goal_yaw (start_yaw is the
    robot's heading before the path, turned away from on the spot, so it sets no point's yaw)."""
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


class PlannerCore:
    def __init__(self, params: PlannerParams, robot: RobotParams, seed: int):
        from ompl import util as ou

        global _SEEDED
        ou.setLogLevel(ou.LogLevel.LOG_WARN)
        if not _SEEDED:  # OMPL's sampler: the same seed gives the same plans (settable once)
            ou.RNG.setSeed(max(1, seed))
            _SEEDED = True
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
        lethal since the last update are measured against the plan (a few, against the ~3 ms of a
        whole-map distance field); cells that cleared leave it a lower bound, so a plan can be
        called blocked too early (it is then re-planned on the exact field), never too late."""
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
        reason = ""
        if self.path is not None:
            i = int(np.argmin(np.linalg.norm(self.path[:, :2] - np.asarray(pose[:2]), axis=1)))
        if self.path is None:
            reason = "no plan"
        elif goal != self.goal:
            reason = "new goal"
        else:
            if point_to_polyline_distance(np.array([pose[:2]]), self.path[:, :2])[0] > self.params.replan_off_plan_m:
                reason = "off the plan"
            else:
                rest = self.path[i:, :3]
                far = np.linalg.norm(rest[:, :2] - rest[-1, :2], axis=1) > END_RELAX_M
                if (self.clear[i:][far] < self.params.blocked_clearance_m).any():
                    reason = "plan blocked"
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

    def _committed(self, fp: GridFootprint, i: int, v: float) -> np.ndarray | None:
        """The stretch of the current plan from index i that the robot, at speed v, drives anyway
        before it could stop (braking at half the limit, plus the plan's 3-tick delivery and a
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


def _end_need(fp: GridFootprint, pose, need: float) -> float:
    """What a state near this end must keep: `need`, or less when the end itself has less (at
    worst a little less than the end has: the robot can always leave where it stands, and reach a
    goal the conservative footprint cover sees too close; the controller's guard has the last word)."""
    c = fp.clearance(*pose)
    return need if c >= need else min(END_MIN_CLEARANCE_M, c - END_SLACK_M)


def _required(fp: GridFootprint, xy: np.ndarray, start, goal, need: float) -> np.ndarray:
    """(N,) clearance [m] poses at xy must keep: `need`, relaxed near an end that has less itself."""
    required = np.full(len(xy), need)
    for end in (start, goal):
        near = np.linalg.norm(xy - np.asarray(end[:2]), axis=1) < END_RELAX_M
        required[near] = np.minimum(required[near], _end_need(fp, end, need))
    return required


def _segment_ok(fp: GridFootprint, a: np.ndarray, b: np.ndarray, start, goal, need: float, spacing: float) -> bool:
    n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing)))
    xy = a + (np.arange(n + 1)[:, None] / n) * (b - a)
    yaw = math.atan2(b[1] - a[1], b[0] - a[0])
    poses = np.column_stack((xy, np.full(n + 1, yaw)))
    return bool((fp.clearances(poses) >= _required(fp, xy, start, goal, need) - 1e-9).all())


def shortcut(fp: GridFootprint, xy: np.ndarray, start, goal, need: float, spacing: float) -> np.ndarray:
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
    yaw = tangent_yaws(xy, start[2], goal[2])
    poses = np.column_stack((xy, yaw))
    # the turns on the spot: at the start, at every corner, at the goal
    turns = [turn_poses(xy[0, 0], xy[0, 1], start[2], yaw[0])]
    for i in np.nonzero(np.abs(wrap_angle(np.diff(yaw))) > 1e-3)[0] + 1:
        turns.append(turn_poses(xy[i, 0], xy[i, 1], yaw[i - 1], yaw[i]))
    turns.append(turn_poses(xy[-1, 0], xy[-1, 1], yaw[-1], goal[2]))
    checks = np.vstack([poses] + turns)
    if (fp.clearances(checks) < _required(fp, checks[:, :2], start, goal, need) - 1e-9).any():
        return None
    poses[-1, 2] = goal[2]
    return np.column_stack((poses, fp.clearances(poses)))


def ompl_plan(fp: GridFootprint, start, goal, params: PlannerParams, need: float,
              info: dict) -> np.ndarray | None:
    """One OMPL query; OMPL objects stay local to this function (nanobind leaks otherwise)."""
    from ompl import base as ob
    from ompl import geometric as og

    model = params.motion_model
    if model == "se2":
        space = ob.SE2StateSpace()
    elif model == "reeds_shepp":
        space = ob.ReedsSheppStateSpace(params.turning_radius_m)
    else:
        space = ob.DubinsStateSpace(params.turning_radius_m)
    grid = fp.grid
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, grid.origin_xy[0])
    bounds.setLow(1, grid.origin_xy[1])
    bounds.setHigh(0, grid.origin_xy[0] + grid.width * grid.resolution_m)
    bounds.setHigh(1, grid.origin_xy[1] + grid.height * grid.resolution_m)
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    sx, sy, gx, gy = float(start[0]), float(start[1]), float(goal[0]), float(goal[1])
    need_s, need_g = _end_need(fp, start, need), _end_need(fp, goal, need)
    relax2 = END_RELAX_M**2
    checks = [0]
    clearance = fp.clearance

    def valid(s) -> bool:
        checks[0] += 1
        x, y = s.getX(), s.getY()
        c = clearance(x, y, s.getYaw())
        if c >= need:
            return True
        if (x - sx) ** 2 + (y - sy) ** 2 < relax2 and c >= need_s:
            return True
        return bool((x - gx) ** 2 + (y - gy) ** 2 < relax2 and c >= need_g)

    setup.setStateValidityChecker(valid)
    si = setup.getSpaceInformation()
    extent = max(grid.width, grid.height) * grid.resolution_m
    si.setStateValidityCheckingResolution(grid.resolution_m / extent)  # one cell per check
    a, b = space.allocState(), space.allocState()
    a.setXY(sx, sy)
    a.setYaw(_ompl_yaw(start[2]))
    b.setXY(gx, gy)
    b.setYaw(_ompl_yaw(goal[2]))
    setup.setStartAndGoalStates(a, b, 0.05)
    planner = {"rrtconnect": og.RRTConnect, "rrtstar": og.RRTstar, "informedrrtstar": og.InformedRRTstar,
               "bitstar": og.BITstar}[params.planner](si)
    setup.setPlanner(planner)
    out = None
    if valid(a) and valid(b):
        if params.planner != "rrtconnect":  # RRTConnect stops at its first solution
            # informed sampling needs a cost-to-go heuristic the bindings cannot take from Python:
            # informedrrtstar keeps path length
            plain = params.clearance_cost_weight <= 0 or params.planner == "informedrrtstar"
            objective = (ob.PathLengthOptimizationObjective(si) if plain
                         else clearance_objective_type()(si, clearance, params))
            setup.setOptimizationObjective(objective)
        budget = checks[0] + params.check_budget
        import time  # the cap counts this thread's CPU, not wall time: load cannot cut a query short

        cpu_deadline = time.thread_time() + params.solve_time_s
        ptc = ob.PlannerTerminationCondition(
            lambda: checks[0] >= budget or time.thread_time() >= cpu_deadline)
        status = setup.solve(ptc)
        info["solve_checks"] = checks[0]
        if str(status) == "Exact solution":
            path = setup.getSolutionPath()
            if params.simplify:
                simplifier = og.PathSimplifier(si)
                simplifier.reduceVertices(path)
                if model != "se2":  # se2 keeps its corners: the robot turns on the spot there
                    simplifier.smoothBSpline(path, 3)
            if model != "se2":  # se2's segments are straight in x-y: its vertices are enough
                path.interpolate(max(2, int(math.ceil(path.length() / params.waypoint_spacing_m * 2))))
            states = np.array([[path.getState(i).getX(), path.getState(i).getY(), path.getState(i).getYaw()]
                               for i in range(path.getStateCount())])
            out = states
        setup.setStateValidityChecker(lambda s: True)  # drop the closure's captures (nanobind leaks)
        if params.planner != "rrtconnect":
            setup.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))  # and the objective's
    info["checks"] += checks[0]
    if out is None:
        return None
    if model == "se2":
        return drivable(fp, out[:, :2], start, goal, params, need)
    out[-1, 2] = goal[2]
    cleared = fp.clearances(out)
    # OMPL checks motions at a resolution; the interpolated curve between its checks (and after the
    # B-spline) may come a few mm closer: such a path does not keep what was asked
    if (cleared < _required(fp, out[:, :2], start, goal, need) - 1e-9).any():
        info["curve_too_close"] = info.get("curve_too_close", 0) + 1
        return None
    return np.column_stack((out, cleared))


@functools.cache
def clearance_objective_type():
    """ob.OptimizationObjective subclass whose motion cost is the costmap's: length x (1 + weight
    exp(-(clearance - clearance_m) / scale)) at the motion's midpoint. Built on first use (OMPL is
    imported lazily). The bindings dispatch a Python motionCost of the base class (checked: RRT*
    calls it); StateCostIntegralObjective's stateCost hook is not dispatched."""
    from ompl import base as ob

    class ClearanceObjective(ob.OptimizationObjective):
        def __init__(self, si, clearance, params: PlannerParams):
            super().__init__(si)
            self.clearance = clearance
            self.weight, self.scale, self.floor = (params.clearance_cost_weight, params.clearance_cost_scale_m,
                                                  params.clearance_m)

        def stateCost(self, s):
            return ob.Cost(0.0)

        def motionCost(self, s1, s2):
            c = self.clearance((s1.getX() + s2.getX()) / 2, (s1.getY() + s2.getY()) / 2, s1.getYaw())
            length = self.getSpaceInformation().distance(s1, s2)
            return ob.Cost(length * (1.0 + self.weight * math.exp(-max(c - self.floor, 0.0) / self.scale)))

    return ClearanceObjective


def _ompl_yaw(yaw: float) -> float:
    """OMPL's SE2 bounds are [-pi, pi): a goal at exactly pi would be out of bounds."""
    return (float(yaw) + math.pi) % (2 * math.pi) - math.pi


SQRT2 = math.sqrt(2.0)
_MOVES = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
          (1, 1, SQRT2), (1, -1, SQRT2), (-1, 1, SQRT2), (-1, -1, SQRT2)]


def astar(fp: GridFootprint, start, goal, need: float) -> np.ndarray | None:
    """8-connected grid A* (the study's baseline): a cell is free when the circumscribed circle
    keeps `need`; step cost = length x (1 + 2 x shortfall from 2 x need, in units of need), which
    prefers clearance the way a costmap cost does. (M, 2) cell centres [m] or None."""
    grid = fp.grid
    r_circ = abs(fp.centres[-1]) + fp.radius
    clear = fp.dist - r_circ
    free = clear >= need
    s = tuple(int(v) for v in grid.to_cell(np.array([start[:2]]))[0])
    g = tuple(int(v) for v in grid.to_cell(np.array([goal[:2]]))[0])
    near = np.zeros_like(free)
    for c, r in (s, g):  # the ends may sit closer to obstacles: a disc around each is opened
        rr = int(END_RELAX_M / grid.resolution_m)
        r0, r1, c0, c1 = max(0, r - rr), min(grid.height, r + rr + 1), max(0, c - rr), min(grid.width, c + rr + 1)
        near[r0:r1, c0:c1] = True
    free |= near & (fp.dist > fp.radius)
    if not (grid.inside(np.array([s[0], g[0]]), np.array([s[1], g[1]])).all() and free[s[1], s[0]]
            and free[g[1], g[0]]):
        return None
    penalty = (1.0 + 2.0 * np.clip((2 * need - clear) / max(need, 1e-3), 0.0, 2.0)).tolist()
    free_l = free.tolist()
    h, w = grid.height, grid.width
    best = {s: 0.0}
    parent = {s: s}
    heap = [(0.0, 0.0, s)]
    while heap:
        _, gcost, cur = heapq.heappop(heap)
        if cur == g:
            break
        if gcost > best[cur]:
            continue
        cx, cy = cur
        for dx, dy, step in _MOVES:
            nx, ny = cx + dx, cy + dy
            if not (0 <= nx < w and 0 <= ny < h) or not free_l[ny][nx]:
                continue
            ng = gcost + step * penalty[ny][nx]
            if ng < best.get((nx, ny), math.inf):
                best[(nx, ny)] = ng
                parent[(nx, ny)] = cur
                heapq.heappush(heap, (ng + math.hypot(g[0] - nx, g[1] - ny), ng, (nx, ny)))
    if g not in parent:
        return None
    cells = [g]
    while cells[-1] != s:
        cells.append(parent[cells[-1]])
    cells.reverse()
    c = np.array(cells)
    xy = grid.cell_center(c[:, 0], c[:, 1])
    xy[0], xy[-1] = start[:2], goal[:2]
    return xy


# ---- shell --------------------------------------------------------------------------------------
class Shell:
    def __init__(self, ctx):
        sc = ctx.scenario
        self.ctx = ctx
        self.core = PlannerCore(sc.planner, sc.robot, sc.seed)
        self.estimate = f"estimate/{ctx.args.drive_with}"
        self.drive = DriveInputs(sc, self.estimate)
        self._sent: tuple = (None, [])  # the plan last sent and its PoseStamped list
        ctx.stats.update(planning_time_s=[], plan_checks=[], replan_reasons={}, failures=0,
                         planner=sc.planner.planner, motion_model=sc.planner.motion_model)

    def on_tick(self, tick: int, inputs: dict):
        import time

        from zenav.common.protocol import messages
        from zenav.common.errors import MessageRejected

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
            stats = self.ctx.stats
            stats["planning_time_s"].append(time.perf_counter() - t0)
            stats["plan_checks"].append(result.info.get("checks", 0))
            stats["replan_reasons"][result.reason] = stats["replan_reasons"].get(result.reason, 0) + 1
            line = f"{result.status}: {result.reason} ({1e3 * stats['planning_time_s'][-1]:.0f} ms)"
            failed = result.status == "failed"
            stats["failures"] += int(failed)
            (self.ctx.log.warning if failed else self.ctx.log.info)(line)
            self.ctx.rerun.text("logs/planner", line, "WARN" if failed else "INFO")
            self.ctx.rerun.scalars("metrics/planning_time_s", [stats["planning_time_s"][-1]])
            if result.path is not None and not failed:
                xyz = np.column_stack((result.path[:, :2], np.full(len(result.path), 0.02)))
                self.ctx.rerun.path("world/plan", xyz)
                self.ctx.rerun.scalars("metrics/plan_min_clearance_m", [float(result.path[:, 3].min())])
        return [("plan", self._message(tick, result.path))]

    def _message(self, tick: int, path: np.ndarray | None):
        """The Path of the current plan at `tick`: its poses are stamped with the tick the plan was
        made and built once, so a plan sent again differs only in the Path's own stamp (and the
        controller does not decode it again)."""
        from zenav.common.protocol import messages
        from zenav.common.protocol.clock import tick_to_ns

        if path is None:
            return messages.path_message(tick_to_ns(tick), [])
        if path is not self._sent[0]:
            self._sent = (path, messages.path_poses(tick_to_ns(tick), path))
        return messages.path_message(tick_to_ns(tick), self._sent[1])


def main(argv=None) -> int:
    from zenav.common.runtime.node import run_process

    return run_process("planner", __doc__, Shell, argv)

