"""Synthetic costmaps for the planner and footprint tests: an 8 x 6 m room built cell by cell, and a
10 x 8 m floor with a wall (with or without a gap) whose sides lie on cell edges, checked by brute
force against the robot's rectangle."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from zenav.common.footprint import GridFootprint, distance_field
from zenav.common.grid import LETHAL, GridSpec
from zenav.common.scenario.params import PlannerParams, RobotParams
from zenav.processes.planner.paths import END_RELAX_M

ROBOT = RobotParams()
RES = 0.05


# ---- the walled room, filled cell by cell -------------------------------------------------------
def empty_grid(size_m=(8.0, 6.0)) -> tuple[np.ndarray, GridSpec]:
    grid = GridSpec.covering(size_m, RES, margin_m=0.0)
    cost = np.zeros(grid.shape, np.int8)
    cost[0, :] = cost[-1, :] = cost[:, 0] = cost[:, -1] = LETHAL  # walls all round
    return cost, grid


def fill(cost, grid, x0, x1, y0, y1):
    """Mark the cells whose centres lie in [x0, x1] x [y0, y1] lethal."""
    xs = grid.cell_center(np.arange(grid.width), np.zeros(grid.width, int))[:, 0]
    ys = grid.cell_center(np.zeros(grid.height, int), np.arange(grid.height))[:, 1]
    cols = np.nonzero((xs >= x0) & (xs <= x1))[0]
    rows = np.nonzero((ys >= y0) & (ys <= y1))[0]
    cost[np.ix_(rows, cols)] = LETHAL


def footprint(cost, grid) -> GridFootprint:
    return GridFootprint(distance_field(cost, grid.resolution_m), grid, ROBOT.length_m, ROBOT.width_m)


def wall_with_gap(gap_y=(2.0, 4.0)):
    cost, grid = empty_grid()
    fill(cost, grid, 3.8, 4.2, 0.0, gap_y[0])
    fill(cost, grid, 3.8, 4.2, gap_y[1], 6.0)
    return cost, grid


# ---- the floor with a wall at x = 5 -------------------------------------------------------------
GRID = GridSpec(RES, (0.0, 0.0), 200, 160)  # 10 m x 8 m
START = (1.5, 2.0, 0.0)
GOAL = (8.5, 2.0, 0.0)
GAP = (5.0, 6.5)  # [m] the opening in the wall at x = 5
WALLS_WITH_GAP = [((4.9, 0.0), (5.1, GAP[0])), ((4.9, GAP[1]), (5.1, 8.0))]
WALL_CLOSED = [((4.9, 0.0), (5.1, 8.0))]


def costmap(walls, background: int = 0) -> np.ndarray:
    """int8 costmap with LETHAL exactly over the wall rectangles (their sides lie on cell edges)."""
    cost = np.full(GRID.shape, background, np.int8)
    for (x0, y0), (x1, y1) in walls:
        cost[round(y0 / RES):round(y1 / RES), round(x0 / RES):round(x1 / RES)] = LETHAL
    return cost


def footprint_distance(poses: np.ndarray, walls, step: float = 0.002) -> np.ndarray:
    """Brute force: distance [m] from the robot's rectangle at each pose to the nearest wall
    rectangle, from points every `step` along the rectangle's outline."""
    hl, hw = ROBOT.length_m / 2, ROBOT.width_m / 2
    u = np.arange(-hl, hl + step, step)
    v = np.arange(-hw, hw + step, step)
    outline = np.vstack([np.column_stack((u, np.full_like(u, hw))), np.column_stack((u, np.full_like(u, -hw))),
                         np.column_stack((np.full_like(v, hl), v)), np.column_stack((np.full_like(v, -hl), v))])
    out = np.full(len(poses), np.inf)
    for i, (x, y, yaw) in enumerate(poses[:, :3]):
        c, s = math.cos(yaw), math.sin(yaw)
        wx = x + c * outline[:, 0] - s * outline[:, 1]
        wy = y + s * outline[:, 0] + c * outline[:, 1]
        for (x0, y0), (x1, y1) in walls:
            dx = np.maximum(np.maximum(x0 - wx, wx - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - wy, wy - y1), 0.0)
            out[i] = min(out[i], float(np.hypot(dx, dy).min()))
    return out


def params(**kw) -> PlannerParams:
    return dataclasses.replace(PlannerParams(), **kw)


def check_plan(path: np.ndarray, walls, p: PlannerParams, start=START, goal=GOAL):
    assert path.ndim == 2 and path.shape[1] == 4
    assert np.allclose(path[0, :2], start[:2], atol=1e-6)
    assert np.linalg.norm(path[-1, :2] - np.asarray(goal[:2])) <= 0.05 + 1e-9
    assert path[-1, 2] == pytest.approx(goal[2], abs=1e-12)
    steps = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1)
    assert np.all(steps <= p.waypoint_spacing_m + 1e-9)
    away = (np.linalg.norm(path[:, :2] - np.asarray(start[:2]), axis=1) > END_RELAX_M) & \
        (np.linalg.norm(path[:, :2] - np.asarray(goal[:2]), axis=1) > END_RELAX_M)
    true = footprint_distance(path, walls)
    assert np.all(true[away] >= p.clearance_m), true[away].min()
    assert np.all(true > 0)  # nowhere does the footprint touch a wall
    assert np.all(path[:, 3] <= true + 1e-9)  # the plan's clearance column is never optimistic
