"""Planner core: footprint checks against the grid, OMPL and A* plans, replanning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zenav.common.footprint import (GridFootprint, clearances_to_cells, cover_overhang_m, distance_field,
                              footprint_clearance_to_boxes, rectangle_corners)
from zenav.common.grid import LETHAL, GridSpec
from zenav.common.scenario.params import PlannerParams, RobotParams
from zenav.processes.planner.shell import PlannerCore, plan_path

ROBOT = RobotParams()
RES = 0.05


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


def exact_clearance(pose, cost, grid) -> float:
    """Brute force: distance from the rotated rectangle to every lethal cell's square."""
    rows, cols = np.nonzero(cost == LETHAL)
    lo = np.column_stack((cols, rows)) * grid.resolution_m + grid.origin_xy
    squares = [np.array([[x, y], [x + RES, y], [x + RES, y + RES], [x, y + RES]]) for x, y in lo]
    return float(footprint_clearance_to_boxes(np.array([pose]), ROBOT.length_m, ROBOT.width_m, squares)[0])


def test_rotating_the_footprint_changes_whether_a_cell_is_hit():
    cost, grid = empty_grid()
    fill(cost, grid, 4.36, 4.39, 3.0, 3.04)  # one cell, its near edge 0.35 m ahead of (4, 3.025)
    fp = footprint(cost, grid)
    assert fp.clearance(4.0, 3.025, 0.0) < 0  # along the 0.73 m length: inside
    assert fp.clearance(4.0, 3.025, math.pi / 2) > 0  # across the 0.50 m width: clear
    assert exact_clearance((4.0, 3.025, 0.0), cost, grid) == 0.0
    assert exact_clearance((4.0, 3.025, math.pi / 2), cost, grid) == pytest.approx(0.35 - 0.2495)


def test_grid_clearance_is_never_optimistic_and_at_most_a_cover_and_a_cell_pessimistic():
    cost, grid = empty_grid((4.0, 4.0))
    cost[:] = 0  # no walls: one block only keeps the brute force small
    fill(cost, grid, 1.8, 2.2, 1.0, 1.3)
    fp = footprint(cost, grid)
    rng = np.random.default_rng(3)
    excess = cover_overhang_m(ROBOT.length_m, ROBOT.width_m)  # the discs' reach beyond the ends
    assert 0.1 < excess < 0.2
    for _ in range(60):
        pose = (rng.uniform(1.0, 3.0), rng.uniform(1.6, 3.0), rng.uniform(-math.pi, math.pi))
        grid_c, exact = fp.clearance(*pose), exact_clearance(pose, cost, grid)
        assert grid_c <= exact + 1e-9
        assert grid_c >= exact - excess - RES * math.sqrt(2) - 1e-9
    poses = np.array([(2.0, 2.0, 0.3), (1.5, 2.5, -1.0)])
    assert np.allclose(fp.clearances(poses), [fp.clearance(*p) for p in poses])


def test_box_distance_matches_a_sampled_boundary():
    box = rectangle_corners((3.0, 1.0, 0.4), 1.0, 0.6)
    pose = (1.6, 1.9, 1.1)
    d = footprint_clearance_to_boxes(np.array([pose]), ROBOT.length_m, ROBOT.width_m, [box])[0]
    robot = rectangle_corners(pose, ROBOT.length_m, ROBOT.width_m)

    def boundary(c):
        t = np.linspace(0, 1, 400)[:, None]
        return np.vstack([a + t * (b - a) for a, b in zip(c, np.roll(c, -1, axis=0))])

    a, b = boundary(robot), boundary(box)
    sampled = np.min(np.linalg.norm(a[:, None] - b[None], axis=2))
    assert d == pytest.approx(sampled, abs=5e-3)
    assert footprint_clearance_to_boxes(np.array([(3.0, 1.0, 0.0)]), 0.7, 0.5, [box])[0] == 0.0


def wall_with_gap(gap_y=(2.0, 4.0)):
    cost, grid = empty_grid()
    fill(cost, grid, 3.8, 4.2, 0.0, gap_y[0])
    fill(cost, grid, 3.8, 4.2, gap_y[1], 6.0)
    return cost, grid


@pytest.mark.parametrize("planner,model", [("rrtconnect", "se2"), ("rrtstar", "se2"), ("rrtconnect", "dubins"),
                                           ("rrtconnect", "reeds_shepp"), ("bitstar", "se2"),
                                           ("astar", "se2")])
def test_plans_keep_the_clearance_and_join_start_and_goal(planner, model):
    cost, grid = wall_with_gap()
    params = PlannerParams(planner=planner, motion_model=model, check_budget=4000)
    fp = footprint(cost, grid)
    start, goal = (1.5, 1.5, 0.0), (6.5, 4.5, math.pi / 2)
    path, info = plan_path(fp, start, goal, params)
    assert path is not None, info
    assert np.allclose(path[0, :2], start[:2], atol=0.05) and np.allclose(path[-1, :2], goal[:2], atol=0.05)
    # the clearance published in z is the footprint's, and every pose keeps what was asked
    assert np.allclose(path[:, 3], fp.clearances(path[:, :3]))
    assert path[:, 3].min() >= info["clearance_asked_m"] - 1e-9
    gaps = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1)
    assert gaps.max() <= params.waypoint_spacing_m + 0.05


def test_the_preferred_clearance_gives_way_to_the_minimum_in_a_narrow_gap():
    # 1.1 m gap: the 0.5 m wide robot keeps 0.3 m each side at best, less than preferred 0.35 m
    cost, grid = wall_with_gap((2.45, 3.55))
    params = PlannerParams(motion_model="se2", clearance_m=0.1, preferred_clearance_m=0.35,
                           check_budget=60000)
    path, info = plan_path(footprint(cost, grid), (1.5, 3.0, 0.0), (6.5, 3.0, 0.0), params)
    assert path is not None
    assert info["clearance_asked_m"] == 0.1
    assert 0.1 <= path[:, 3].min() < 0.35


def test_no_path_is_a_status_and_the_old_plan_is_kept_until_a_new_one_exists():
    cost, grid = empty_grid()
    core = PlannerCore(PlannerParams(check_budget=5000), ROBOT, seed=1)
    start, goal = (1.5, 3.0, 0.0), (6.5, 3.0, 0.0)
    first = core.update(cost, grid, start, goal)
    assert first.status == "replanned" and first.reason == "no plan"
    assert core.update(cost, grid, start, goal).status == "ok"
    # a wall across the whole floor: the plan is blocked and nothing replaces it
    blocked = cost.copy()
    fill(blocked, grid, 3.9, 4.1, 0.0, 6.0)
    result = core.update(blocked, grid, start, goal)
    assert (result.status, result.reason) == ("failed", "plan blocked")
    assert result.path is first.path
    assert core.failures == 1


def test_a_plan_that_becomes_blocked_is_replaced_by_one_around_the_obstacle():
    cost, grid = empty_grid()
    core = PlannerCore(PlannerParams(), ROBOT, seed=1)
    start, goal = (1.5, 3.0, 0.0), (6.5, 3.0, 0.0)
    old = core.update(cost, grid, start, goal).path
    # a pallet on the old plan's middle
    mid = old[len(old) // 2]
    fill(cost, grid, mid[0] - 0.3, mid[0] + 0.3, mid[1] - 0.3, mid[1] + 0.3)
    result = core.update(cost, grid, start, goal)
    assert (result.status, result.reason) == ("replanned", "plan blocked")
    assert result.path[:, 3].min() >= core.params.clearance_m - 1e-9
    assert footprint(cost, grid).clearances(result.path[:, :3]).min() >= core.params.clearance_m - 1e-9


def test_clearance_to_new_cells_updates_a_plan_exactly_as_a_fresh_field_would():
    rng = np.random.default_rng(3)
    cost, grid = empty_grid()
    poses = np.column_stack((rng.uniform(0.5, 7.5, 300), rng.uniform(0.5, 5.5, 300), rng.uniform(-3, 3, 300)))
    poses[:5, :2] = (-1.0, 3.0)  # the cover leaves the grid: -1, as on the field
    old = footprint(cost, grid).clearances(poses)
    grown = cost.copy()
    for _ in range(5):
        fill(grown, grid, *sorted(rng.uniform(0.5, 7.5, 2)), *sorted(rng.uniform(0.5, 5.5, 2)))
    rows, cols = np.nonzero((grown == LETHAL) & (cost != LETHAL))
    near = clearances_to_cells(poses, np.column_stack((cols, rows)), grid, ROBOT.length_m, ROBOT.width_m)
    assert np.allclose(np.minimum(old, near), footprint(grown, grid).clearances(poses))
    assert np.all(np.minimum(old, near)[:5] == -1.0)
    assert np.all(clearances_to_cells(poses, np.zeros((0, 2)), grid, ROBOT.length_m, ROBOT.width_m) == np.inf)


def test_the_plan_check_needs_no_distance_field_until_the_plan_is_blocked():
    cost, grid = empty_grid()
    core = PlannerCore(PlannerParams(), ROBOT, seed=1)
    start, goal = (1.5, 3.0, 0.0), (6.5, 3.0, 0.0)
    old = core.update(cost, grid, start, goal).path
    fields = core.fields
    # a box away from the plan: kept, and checked without a whole-map field
    fill(cost, grid, 1.0, 1.4, 0.4, 0.8)
    assert core.update(cost, grid, start, goal).status == "ok"
    assert core.fields == fields
    assert np.allclose(core.clear, footprint(cost, grid).clearances(old[:, :3]))
    # cells that clear leave the kept clearances a lower bound; a box on the plan blocks it
    cleared = cost.copy()
    fill(cleared, grid, 1.0, 1.4, 0.4, 0.8)
    cleared[(cleared == LETHAL)] = 0
    cleared[0, :] = cleared[-1, :] = cleared[:, 0] = cleared[:, -1] = LETHAL
    assert core.update(cleared, grid, start, goal).status == "ok"
    assert np.all(core.clear <= footprint(cleared, grid).clearances(old[:, :3]) + 1e-12)
    mid = old[len(old) // 2]
    fill(cleared, grid, mid[0] - 0.2, mid[0] + 0.2, mid[1] - 0.2, mid[1] + 0.2)
    result = core.update(cleared, grid, start, goal)
    assert (result.status, result.reason) == ("replanned", "plan blocked")
    assert core.fields == fields + 1


def test_leaving_the_plan_or_a_new_goal_triggers_a_replan():
    cost, grid = empty_grid()
    core = PlannerCore(PlannerParams(), ROBOT, seed=1)
    core.update(cost, grid, (1.5, 3.0, 0.0), (6.5, 3.0, 0.0))
    off = core.update(cost, grid, (1.5, 3.0 + core.params.replan_off_plan_m + 0.6, 0.0), (6.5, 3.0, 0.0))
    assert (off.status, off.reason) == ("replanned", "off the plan")
    new = core.update(cost, grid, (1.5, 3.9, 0.0), (6.5, 1.5, 0.0))
    assert (new.status, new.reason) == ("replanned", "new goal")
    assert np.allclose(new.path[-1, :2], (6.5, 1.5), atol=0.05)


def test_a_moving_robot_keeps_the_stretch_it_cannot_stop_before():
    cost, grid = empty_grid()
    core = PlannerCore(PlannerParams(), ROBOT, seed=1)
    start, goal = (1.5, 3.0, 0.0), (6.5, 3.0, 0.0)
    old = core.update(cost, grid, start, goal).path
    fill(cost, grid, 4.7, 5.3, 2.7, 3.3)  # blocks the straight plan 3 m ahead
    pose = (2.0, float(np.interp(2.0, old[:, 0], old[:, 1])), 0.0)
    result = core.update(cost, grid, pose, goal, v=0.8)
    assert (result.status, result.reason) == ("replanned", "plan blocked")
    i = int(np.argmin(np.linalg.norm(old[:, :2] - pose[:2], axis=1)))
    reach = 0.8**2 / ROBOT.max_linear_decel_mps2 + 0.8 * 0.15 + 0.1
    kept = result.path[: int(reach / 0.1)]
    assert np.allclose(kept[:, :3], old[i:i + len(kept), :3])  # the same poses the robot is on
    standing = PlannerCore(PlannerParams(), ROBOT, seed=1)
    standing.path, standing.goal = old, goal
    assert np.allclose(standing.update(cost, grid, pose, goal, v=0.0).path[0, :2], pose[:2], atol=0.06)


def test_the_clearance_objective_trades_length_for_room_around_a_corner():
    """RRT* with path length alone hugs the wall's end; with the costmap cost it keeps off it."""
    from ompl import util as ou

    cost, grid = empty_grid()
    fill(cost, grid, 3.8, 4.2, 0.0, 3.2)  # a wall from the south, open above y = 3.2
    fp = footprint(cost, grid)
    start, goal = (1.5, 1.5, 0.0), (6.5, 1.5, 0.0)
    found = {}
    for weight in (0.0, 4.0):
        ou.RNG.setSeed(11)
        params = PlannerParams(planner="rrtstar", check_budget=30000, clearance_cost_weight=weight)
        path, info = plan_path(fp, start, goal, params)
        assert path is not None, info
        found[weight] = path
    near = {w: float(p[:, 3].min()) for w, p in found.items()}
    length = {w: float(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1).sum()) for w, p in found.items()}
    assert near[4.0] > near[0.0] + 0.1, near
    assert length[4.0] > length[0.0], length  # the room is paid for in length
