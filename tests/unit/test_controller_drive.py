"""processes/controller/shell.py: a drive simulated with the exact unicycle stays within the robot's
limits, arrives within the goal tolerances, turns on the spot when the path is behind."""

import math

import numpy as np
import pytest

from zenav.common.protocol.clock import DT_S
from zenav.common.geometry import wrap_angle
from zenav.common.scenario.params import ControllerParams, RobotParams
from zenav.processes.controller.shell import ControllerCore, approach_velocity_scaling, lookahead_point
from zenav.processes.planner.shell import resample, tangent_yaws

ROBOT = RobotParams()
PARAMS = ControllerParams()
EPS = 1e-12


def plan_through(points, goal_yaw: float, spacing_m: float = 0.1, clearance_m: float = 2.0) -> np.ndarray:
    xy = resample(np.asarray(points, dtype=float), spacing_m)
    yaw = tangent_yaws(xy, 0.0, goal_yaw)
    yaw[-1] = goal_yaw
    return np.column_stack((xy, yaw, np.full(len(xy), clearance_m)))


def drive(plan, goal, start, max_ticks: int = 6000):
    """Integrate the unicycle exactly under each command; stop a second after 'arrived'."""
    core = ControllerCore(PARAMS, ROBOT)
    x, y, yaw = start
    log = []
    after = 0
    for _ in range(max_ticks):
        cmd = core.step((x, y, yaw), plan, goal)
        log.append((x, y, yaw, cmd.v, cmd.w, cmd.mode))
        if abs(cmd.w) > 1e-12:
            x += cmd.v / cmd.w * (math.sin(yaw + cmd.w * DT_S) - math.sin(yaw))
            y -= cmd.v / cmd.w * (math.cos(yaw + cmd.w * DT_S) - math.cos(yaw))
        else:
            x += cmd.v * DT_S * math.cos(yaw)
            y += cmd.v * DT_S * math.sin(yaw)
        yaw = wrap_angle(yaw + cmd.w * DT_S)
        if cmd.mode == "arrived":
            after += 1
            if after > 60:
                break
    return (x, y, yaw), log


def check_limits(log):
    v = np.array([0.0] + [r[3] for r in log])
    w = np.array([0.0] + [r[4] for r in log])
    assert np.all(np.abs(v) <= ROBOT.max_linear_speed_mps + EPS)
    assert np.all(np.abs(w) <= ROBOT.max_angular_speed_radps + EPS)
    dv, dw = np.diff(v), np.diff(w)
    assert np.all(dv <= ROBOT.max_linear_accel_mps2 * DT_S + EPS)
    assert np.all(-dv <= ROBOT.max_linear_decel_mps2 * DT_S + EPS)
    assert np.all(np.abs(dw) <= ROBOT.max_angular_accel_radps2 * DT_S + EPS)


def check_arrived(final, goal, log):
    modes = [r[5] for r in log]
    assert "arrived" in modes
    first = modes.index("arrived")
    assert all(m == "arrived" for m in modes[first:])
    x, y, yaw = final
    assert math.hypot(x - goal[0], y - goal[1]) <= PARAMS.goal_tolerance_m
    assert abs(wrap_angle(yaw - goal[2])) <= PARAMS.goal_yaw_tolerance_rad
    assert log[-1][3] == 0.0 and log[-1][4] == 0.0  # stopped


def test_straight_drive_stays_within_limits_and_arrives_at_the_goal():
    goal = (5.0, 0.0, 0.0)
    final, log = drive(plan_through([(0, 0), (5, 0)], 0.0), goal, (0.0, 0.0, 0.0))
    check_limits(log)
    check_arrived(final, goal, log)
    assert max(r[3] for r in log) == pytest.approx(PARAMS.cruise_speed_mps, abs=1e-9)
    assert max(abs(r[1]) for r in log) < 0.02  # it stayed on the line


def test_l_shaped_drive_stays_within_limits_and_arrives_with_the_goal_heading():
    goal = (4.0, 4.0, math.pi / 2)
    final, log = drive(plan_through([(0, 0), (4, 0), (4, 4)], goal[2]), goal, (0.0, 0.0, 0.0))
    check_limits(log)
    check_arrived(final, goal, log)
    xy = np.array([r[:2] for r in log])
    # distance to the L (the x axis up to x = 4, then the line x = 4)
    to_first = np.hypot(np.maximum(xy[:, 0] - 4, 0) + np.maximum(-xy[:, 0], 0), xy[:, 1])
    to_second = np.hypot(xy[:, 0] - 4, np.maximum(-xy[:, 1], 0) + np.maximum(xy[:, 1] - 4, 0))
    assert np.minimum(to_first, to_second).max() < 0.5


def test_goal_heading_opposite_to_the_approach_is_reached_by_turning_in_place():
    goal = (3.0, 0.0, math.pi)
    final, log = drive(plan_through([(0, 0), (3, 0)], goal[2]), goal, (0.0, 0.0, 0.0))
    check_limits(log)
    check_arrived(final, goal, log)
    align = [r for r in log if r[5] == "align"]
    assert align and max(abs(r[3]) for r in align[30:]) < 1e-9


def test_rotates_in_place_when_the_path_is_behind_the_robot():
    core = ControllerCore(PARAMS, ROBOT)
    plan = plan_through([(0, 0), (-4, 0)], math.pi)
    pose = (0.0, 0.0, 0.0)
    cmd = core.step(pose, plan, (-4.0, 0.0, math.pi))
    assert cmd.mode == "rotate" and cmd.v == 0.0 and cmd.w != 0.0
    final, log = drive(plan, (-4.0, 0.0, math.pi), pose)
    first_track = next(i for i, r in enumerate(log) if r[5] == "track")
    assert all(r[3] == 0.0 for r in log[:first_track])
    assert abs(wrap_angle(log[first_track][2] - math.pi)) < PARAMS.rotate_in_place_rad
    check_limits(log)
    check_arrived(final, (-4.0, 0.0, math.pi), log)


def test_no_plan_brakes_to_idle_within_the_deceleration_limit():
    core = ControllerCore(PARAMS, ROBOT)
    plan = plan_through([(0, 0), (5, 0)], 0.0)
    for _ in range(60):
        core.step((0.0, 0.0, 0.0), plan, (5.0, 0.0, 0.0))
    v0 = core.v
    assert v0 > 0.5
    cmd = core.step((0.0, 0.0, 0.0), None, (5.0, 0.0, 0.0))
    assert cmd.mode == "idle"
    assert v0 - cmd.v == pytest.approx(ROBOT.max_linear_decel_mps2 * DT_S, abs=1e-12)


def test_collision_guard_stops_short_of_an_obstacle_on_the_plan():
    core = ControllerCore(PARAMS, ROBOT)
    goal = (6.0, 0.0, 0.0)
    plan = plan_through([(0, 0), (6, 0)], 0.0)
    wall_x = 3.0
    x = 0.0
    for _ in range(900):
        wall = np.column_stack((np.full(21, wall_x), np.linspace(-1, 1, 21)))
        core.set_obstacles(wall - (x, 0.0))  # base frame: the robot drives along +x, yaw 0
        cmd = core.step((x, 0.0, 0.0), plan, goal)
        x += cmd.v * DT_S
    gap = wall_x - (x + ROBOT.length_m / 2)
    assert PARAMS.guard_margin_m <= gap < PARAMS.guard_margin_m + PARAMS.guard_stop_gap_m + 0.1
    assert abs(core.v) < 1e-9


def test_lookahead_point_walks_arc_length_along_the_path():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    assert lookahead_point(xy, 0, 0.5) == pytest.approx([0.5, 0.0])
    assert lookahead_point(xy, 0, 1.5) == pytest.approx([1.0, 0.5])
    assert lookahead_point(xy, 1, 0.25) == pytest.approx([1.0, 0.25])
    assert lookahead_point(xy, 0, 9.0) == pytest.approx([1.0, 1.0])


def test_approach_speed_allows_a_stop_within_half_the_deceleration_limit():
    p = PARAMS
    for remaining in (0.01, 0.1, 0.3, 1.0):
        v = approach_velocity_scaling(0.8, remaining, 2.0, p)
        assert v <= math.sqrt(2 * 0.5 * 2.0 * remaining) + p.min_approach_speed_mps / 2 + 1e-12
    assert approach_velocity_scaling(0.8, 5.0, 2.0, p) == 0.8
