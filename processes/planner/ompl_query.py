"""One OMPL query over the footprint's clearance: the state space over the grid, the state validity
checker (relaxed near the ends), the clearance objective of the optimising planners, a stop after
`check_budget` validity checks, and the solution read back as (N, 4) poses with clearance.

OMPL objects stay local to a query: the bindings (nanobind) leak what a Python callback captures, so
the checker and the objective are replaced by capture-free ones before the query returns."""

from __future__ import annotations

import math
import time

import numpy as np
from ompl import base as ob
from ompl import geometric as og

from zenav.common.footprint import GridFootprint
from zenav.common.grid import GridSpec
from zenav.common.scenario.params import PlannerParams
from zenav.processes.planner.paths import END_RELAX_M, drivable, end_need, required_clearances

PLANNERS = {"rrtconnect": og.RRTConnect, "rrtstar": og.RRTstar, "informedrrtstar": og.InformedRRTstar,
            "bitstar": og.BITstar}
GOAL_THRESHOLD = 0.05  # the distance in state space at which a state counts as the goal


class ClearanceObjective(ob.OptimizationObjective):
    """Motion cost from the costmap: length x (1 + weight exp(-(clearance - clearance_m) / scale))
    at the motion's midpoint. The bindings dispatch a Python motionCost of the base class (RRT*
    calls it); StateCostIntegralObjective's stateCost hook is not dispatched."""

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


def ompl_plan(fp: GridFootprint, start, goal, params: PlannerParams, need: float,
              info: dict) -> np.ndarray | None:
    """A path from start to goal (x, y, yaw) whose footprint keeps `need` [m]: (N, 4) poses with
    clearance, or None. Adds the validity checks spent to info["checks"]."""
    grid = fp.grid
    space = _state_space(params, grid)
    setup = og.SimpleSetup(space)
    checks = [0]
    valid = _validity_checker(fp, start, goal, need, checks)
    setup.setStateValidityChecker(valid)
    si = setup.getSpaceInformation()
    extent = max(grid.width, grid.height) * grid.resolution_m
    si.setStateValidityCheckingResolution(grid.resolution_m / extent)  # one cell per check
    a, b = _state(space, start), _state(space, goal)
    setup.setStartAndGoalStates(a, b, GOAL_THRESHOLD)
    setup.setPlanner(PLANNERS[params.planner](si))
    out = None
    if valid(a) and valid(b):
        out = _solve(setup, si, fp.clearance, params, checks, info)
        setup.setStateValidityChecker(lambda s: True)  # drop the closure's captures
        if params.planner != "rrtconnect":
            setup.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))  # and the objective's
    info["checks"] += checks[0]
    if out is None:
        return None
    if params.motion_model == "se2":
        return drivable(fp, out[:, :2], start, goal, params, need)
    return _checked_curve(fp, out, start, goal, need, info)


def _state_space(params: PlannerParams, grid: GridSpec):
    """The motion model's space, bounded by the grid in x-y."""
    model = params.motion_model
    if model == "se2":
        space = ob.SE2StateSpace()
    elif model == "reeds_shepp":
        space = ob.ReedsSheppStateSpace(params.turning_radius_m)
    else:
        space = ob.DubinsStateSpace(params.turning_radius_m)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, grid.origin_xy[0])
    bounds.setLow(1, grid.origin_xy[1])
    bounds.setHigh(0, grid.origin_xy[0] + grid.width * grid.resolution_m)
    bounds.setHigh(1, grid.origin_xy[1] + grid.height * grid.resolution_m)
    space.setBounds(bounds)
    return space


def _validity_checker(fp: GridFootprint, start, goal, need: float, checks: list[int]):
    """A state is valid when its footprint keeps `need`, or, within END_RELAX_M of an end, what
    that end allows (paths.end_need); each call counts one check in checks[0]."""
    sx, sy, gx, gy = float(start[0]), float(start[1]), float(goal[0]), float(goal[1])
    need_s, need_g = end_need(fp, start, need), end_need(fp, goal, need)
    relax2 = END_RELAX_M**2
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

    return valid


def _state(space, pose):
    state = space.allocState()
    state.setXY(float(pose[0]), float(pose[1]))
    state.setYaw(_ompl_yaw(pose[2]))
    return state


def _solve(setup, si, clearance, params: PlannerParams, checks: list[int],
           info: dict) -> np.ndarray | None:
    """Run the planner until the check budget is spent (or, for rrtconnect, its first solution);
    the solution's (N, 3) states, or None without an exact solution."""
    if params.planner != "rrtconnect":  # RRTConnect stops at its first solution
        setup.setOptimizationObjective(_objective(si, clearance, params))
    budget = checks[0] + params.check_budget
    # the cap counts this thread's CPU, not wall time: load on the machine cannot cut a query short
    cpu_deadline = time.thread_time() + params.solve_time_s
    ptc = ob.PlannerTerminationCondition(
        lambda: checks[0] >= budget or time.thread_time() >= cpu_deadline)
    status = setup.solve(ptc)
    info["solve_checks"] = checks[0]
    if str(status) != "Exact solution":
        return None
    return _solution_states(setup, si, params)


def _objective(si, clearance, params: PlannerParams):
    # informed sampling needs a cost-to-go heuristic the bindings cannot take from Python:
    # informedrrtstar keeps path length
    plain = params.clearance_cost_weight <= 0 or params.planner == "informedrrtstar"
    return ob.PathLengthOptimizationObjective(si) if plain else ClearanceObjective(si, clearance, params)


def _solution_states(setup, si, params: PlannerParams) -> np.ndarray:
    """The solution path, simplified and (for curves) interpolated, as (N, 3) x, y, yaw."""
    path = setup.getSolutionPath()
    se2 = params.motion_model == "se2"
    if params.simplify:
        simplifier = og.PathSimplifier(si)
        simplifier.reduceVertices(path)
        if not se2:  # se2 keeps its corners: the robot turns on the spot there
            simplifier.smoothBSpline(path, 3)
    if not se2:  # se2's segments are straight in x-y: its vertices are enough
        path.interpolate(max(2, int(math.ceil(path.length() / params.waypoint_spacing_m * 2))))
    return np.array([[path.getState(i).getX(), path.getState(i).getY(), path.getState(i).getYaw()]
                     for i in range(path.getStateCount())])


def _checked_curve(fp: GridFootprint, out: np.ndarray, start, goal, need: float,
                   info: dict) -> np.ndarray | None:
    """A reeds_shepp or dubins solution (N, 3), its last yaw the goal's, with clearance; None (and
    counted in info["curve_too_close"]) where it does not keep what was asked."""
    out[-1, 2] = goal[2]
    cleared = fp.clearances(out)
    # OMPL checks motions at a resolution; the interpolated curve between its checks (and after the
    # B-spline) may come a few mm closer: such a path does not keep what was asked
    if (cleared < required_clearances(fp, out[:, :2], start, goal, need) - 1e-9).any():
        info["curve_too_close"] = info.get("curve_too_close", 0) + 1
        return None
    return np.column_stack((out, cleared))


def _ompl_yaw(yaw: float) -> float:
    """OMPL's SE2 bounds are [-pi, pi): a goal at exactly pi would be out of bounds."""
    return (float(yaw) + math.pi) % (2 * math.pi) - math.pi
