"""processes/planner/shell.py: plans on a synthetic costmap (a wall with a gap) keep the footprint clear,
checked by brute force; PlannerCore's replanning rules; resampling and headings."""

import dataclasses
import math

import numpy as np
import pytest

from zenav.common.grid import LETHAL, UNKNOWN, GridSpec
from zenav.common.scenario.params import PlannerParams, RobotParams
from zenav.processes.planner.shell import END_RELAX_M, PlannerCore, plan_path, resample, tangent_yaws

RES = 0.05
GRID = GridSpec(RES, (0.0, 0.0), 200, 160)  # 10 m x 8 m
ROBOT = RobotParams()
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


def core(**kw) -> PlannerCore:
    return PlannerCore(params(**kw), ROBOT, seed=1)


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


@pytest.mark.parametrize("planner", ["rrtconnect", "astar"])
def test_plan_through_a_gap_keeps_the_footprint_clear_of_the_wall(planner):
    p = params(planner=planner)
    fp = PlannerCore(p, ROBOT, seed=1).footprint(costmap(WALLS_WITH_GAP), GRID)
    path, info = plan_path(fp, START, GOAL, p)
    assert path is not None, info
    check_plan(path, WALLS_WITH_GAP, p)
    at_wall = np.abs(path[:, 0] - 5.0) < 0.1
    assert at_wall.any() and np.all((path[at_wall, 1] > GAP[0]) & (path[at_wall, 1] < GAP[1]))
    assert np.allclose(path[:, 3], fp.clearances(path[:, :3]))


def test_unknown_cells_count_as_free():
    p = params()
    fp = core().footprint(costmap(WALLS_WITH_GAP, background=UNKNOWN), GRID)
    path, _ = plan_path(fp, START, GOAL, p)
    assert path is not None
    check_plan(path, WALLS_WITH_GAP, p)
    open_fp = core().footprint(costmap([], background=UNKNOWN), GRID)
    straight, _ = plan_path(open_fp, START, GOAL, p)
    length = np.linalg.norm(np.diff(straight[:, :2], axis=0), axis=1).sum()
    assert length < 1.1 * math.dist(START[:2], GOAL[:2])


def test_no_plan_exists_through_a_closed_wall():
    p = params(solve_time_s=0.2)
    path, _ = plan_path(core(solve_time_s=0.2).footprint(costmap(WALL_CLOSED), GRID), START, GOAL, p)
    assert path is None


def test_planner_core_keeps_a_clear_plan_and_replans_when_a_new_costmap_blocks_it():
    pc = core()
    first = pc.update(costmap([]), GRID, START, GOAL)
    assert (first.status, first.reason) == ("replanned", "no plan")
    assert pc.update(costmap([]), GRID, START, GOAL).status == "ok"
    # the first plan crossed x = 5 low down, where the wall now stands
    crossing = np.abs(first.path[:, 0] - 5.0) < 0.2
    assert crossing.any() and np.all(first.path[crossing, 1] < GAP[0])
    blocked = pc.update(costmap(WALLS_WITH_GAP), GRID, START, GOAL)
    assert (blocked.status, blocked.reason) == ("replanned", "plan blocked")
    check_plan(blocked.path, WALLS_WITH_GAP, pc.params)
    assert pc.path is blocked.path and pc.plans == 2


def test_planner_core_keeps_the_old_plan_when_replanning_fails():
    pc = core()
    assert pc.update(costmap(WALLS_WITH_GAP), GRID, START, GOAL).status == "replanned"
    old = pc.path.copy()
    # solve_time_s is a wall-clock cap: short, only for the queries that must fail
    pc.params = dataclasses.replace(pc.params, solve_time_s=0.2)
    result = pc.update(costmap(WALL_CLOSED), GRID, START, GOAL)
    assert (result.status, result.reason) == ("failed", "plan blocked")
    assert np.array_equal(result.path, old) and np.array_equal(pc.path, old)
    assert pc.failures == 1 and pc.plans == 2
    again = pc.update(costmap(WALL_CLOSED), GRID, START, GOAL)
    assert again.status == "failed" and pc.failures == 2


def test_planner_core_replans_for_a_new_goal_and_when_off_the_plan():
    pc = core()
    pc.update(costmap([]), GRID, START, GOAL)
    moved = (START[0] + 1.0, START[1] + 1.5, 0.0)
    off = pc.update(costmap([]), GRID, moved, GOAL)
    assert (off.status, off.reason) == ("replanned", "off the plan")
    assert np.allclose(off.path[0, :2], moved[:2], atol=1e-6)
    new_goal = (8.5, 6.0, math.pi / 2)
    result = pc.update(costmap([]), GRID, moved, new_goal)
    assert (result.status, result.reason) == ("replanned", "new goal")
    assert pc.goal == new_goal and result.path[-1, 2] == pytest.approx(math.pi / 2)


def test_a_new_goal_while_driving_keeps_the_stretch_ahead_of_the_robot_not_the_plans_start():
    pc = core()
    pc.update(costmap([]), GRID, START, GOAL)
    mid = pc.path[len(pc.path) // 2]
    pose = (float(mid[0]), float(mid[1]), float(mid[2]))
    result = pc.update(costmap([]), GRID, pose, (8.5, 6.0, math.pi / 2), v=0.8)
    assert (result.status, result.reason) == ("replanned", "new goal")
    # the committed head is what the robot drives before it could stop: it starts where it is
    assert np.hypot(*(result.path[0, :2] - mid[:2])) < 0.1


def test_resample_spaces_points_evenly_and_keeps_every_vertex():
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.55], [1.0, 0.55], [3.0, 2.0]])
    xy = resample(poly, 0.2)
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert np.all(steps <= 0.2 + 1e-12)
    for vertex in poly:
        assert np.min(np.linalg.norm(xy - vertex, axis=1)) < 1e-12
    assert np.array_equal(xy[0], poly[0]) and np.array_equal(xy[-1], poly[-1])
    assert len(xy) == 1 + 5 + 3 + 1 + int(math.ceil(math.hypot(2, 1.45) / 0.2))


def test_tangent_yaws_point_along_each_segment_and_hold_the_last():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
    yaw = tangent_yaws(xy, 0.3, 2.0)
    assert yaw == pytest.approx([0.0, math.pi / 2, 3 * math.pi / 4, 3 * math.pi / 4])
    assert tangent_yaws(xy[:1], 0.3, 2.0) == pytest.approx([2.0])
