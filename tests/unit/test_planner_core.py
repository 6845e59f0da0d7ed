"""processes/planner/core.py: plan_path with every planner keeps the footprint clear (checked by brute
force on synthetic costmaps: a room filled cell by cell, a wall with a gap), prefers room and gives
it up where a gap is narrow; PlannerCore's replanning rules and the stretch a moving robot keeps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from zenav.common.evaluation.metrics import OFF_PLAN_REASON
from zenav.common.grid import LETHAL, UNKNOWN
from zenav.common.scenario.params import PlannerParams
from zenav.processes.planner.core import PlannerCore, plan_path
from zenav.processes.planner.shell import seed_ompl

from tests.unit.planner_maps import (GAP, GOAL, GRID, ROBOT, START, WALL_CLOSED, WALLS_WITH_GAP, check_plan,
                                     costmap, empty_grid, fill, footprint, params, wall_with_gap)


@pytest.fixture(autouse=True)
def _seeded_ompl():
    """OMPL's sampler seeded before each test, as the planner's shell does at start-up (the core
    takes no seed), so a test plans the same whatever ran before it in this process."""
    seed_ompl(1)


def core(**kw) -> PlannerCore:
    return PlannerCore(params(**kw), ROBOT)


# ---- plan_path -----------------------------------------------------------------------------------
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


@pytest.mark.parametrize("planner", ["rrtconnect", "astar"])
def test_plan_through_a_gap_keeps_the_footprint_clear_of_the_wall(planner):
    p = params(planner=planner)
    fp = PlannerCore(p, ROBOT).footprint(costmap(WALLS_WITH_GAP), GRID)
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


# ---- PlannerCore ---------------------------------------------------------------------------------
def test_no_path_is_a_status_and_the_old_plan_is_kept_until_a_new_one_exists():
    cost, grid = empty_grid()
    core = PlannerCore(PlannerParams(check_budget=5000), ROBOT)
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
    core = PlannerCore(PlannerParams(), ROBOT)
    start, goal = (1.5, 3.0, 0.0), (6.5, 3.0, 0.0)
    old = core.update(cost, grid, start, goal).path
    # a pallet on the old plan's middle
    mid = old[len(old) // 2]
    fill(cost, grid, mid[0] - 0.3, mid[0] + 0.3, mid[1] - 0.3, mid[1] + 0.3)
    result = core.update(cost, grid, start, goal)
    assert (result.status, result.reason) == ("replanned", "plan blocked")
    assert result.path[:, 3].min() >= core.params.clearance_m - 1e-9
    assert footprint(cost, grid).clearances(result.path[:, :3]).min() >= core.params.clearance_m - 1e-9


def test_the_plan_check_needs_no_distance_field_until_the_plan_is_blocked():
    cost, grid = empty_grid()
    core = PlannerCore(PlannerParams(), ROBOT)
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
    core = PlannerCore(PlannerParams(), ROBOT)
    core.update(cost, grid, (1.5, 3.0, 0.0), (6.5, 3.0, 0.0))
    off = core.update(cost, grid, (1.5, 3.0 + core.params.replan_off_plan_m + 0.6, 0.0), (6.5, 3.0, 0.0))
    # the summary counts replans off the plan by this reason (common/evaluation/metrics.py)
    assert (off.status, off.reason) == ("replanned", OFF_PLAN_REASON)
    new = core.update(cost, grid, (1.5, 3.9, 0.0), (6.5, 1.5, 0.0))
    assert (new.status, new.reason) == ("replanned", "new goal")
    assert np.allclose(new.path[-1, :2], (6.5, 1.5), atol=0.05)


def test_a_moving_robot_keeps_the_stretch_it_cannot_stop_before():
    cost, grid = empty_grid()
    core = PlannerCore(PlannerParams(), ROBOT)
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
    standing = PlannerCore(PlannerParams(), ROBOT)
    standing.path, standing.goal = old, goal
    assert np.allclose(standing.update(cost, grid, pose, goal, v=0.0).path[0, :2], pose[:2], atol=0.06)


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
    # solve_time_s is a cap on the CPU time: short, only for the queries that must fail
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
