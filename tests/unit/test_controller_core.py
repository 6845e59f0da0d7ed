"""processes/controller/core.py: drives simulated with the unicycle (Euler steps, or exact arcs) stay
within the robot's limits, arrive within the goal tolerances, turn on the spot when the path is
behind, reverse on Reeds-Shepp pieces, and stop short of obstacles through the collision guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zenav.common.geometry import wrap_angle
from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.params import ControllerParams, RobotParams
from zenav.processes.controller.core import ControllerCore
from zenav.processes.planner.paths import resample, tangent_yaws

ROBOT = RobotParams()
PARAMS = ControllerParams()
EPS = 1e-12


def straight_plan(x0=0.0, x1=4.0, y=0.0, clearance=1.0) -> np.ndarray:
    xs = np.arange(x0, x1 + 1e-9, 0.1)
    return np.column_stack((xs, np.full_like(xs, y), np.zeros_like(xs), np.full_like(xs, clearance)))


def plan_through(points, goal_yaw: float, spacing_m: float = 0.1, clearance_m: float = 2.0) -> np.ndarray:
    xy = resample(np.asarray(points, dtype=float), spacing_m)
    yaw = tangent_yaws(xy, goal_yaw)
    yaw[-1] = goal_yaw
    return np.column_stack((xy, yaw, np.full(len(xy), clearance_m)))


def drive_euler(core, plan, goal, pose, ticks, world_points=None):
    """Euler integration of the commands (the robot does what it is told); the history of
    (x, y, yaw, v, w, mode) after each tick. World obstacle points are fed to the guard each tick."""
    x, y, yaw = pose
    out = []
    for _ in range(ticks):
        if world_points is not None:
            c, s = math.cos(yaw), math.sin(yaw)
            d = world_points - (x, y)
            core.set_obstacles(np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1])))
        cmd = core.step((x, y, yaw), plan, goal)
        x += cmd.v * math.cos(yaw) * DT_S
        y += cmd.v * math.sin(yaw) * DT_S
        yaw += cmd.w * DT_S
        out.append((x, y, yaw, cmd.v, cmd.w, cmd.mode))
    return out


def drive_arcs(plan, goal, start, max_ticks: int = 6000):
    """Integrate the unicycle exactly under each command; stop a second after 'arrived'. The final
    pose, and the log of (x, y, yaw, v, w, mode) before each tick's move."""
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


def test_commands_respect_the_speed_and_acceleration_limits():
    xs = np.linspace(0, 6, 61)
    plan = np.column_stack((xs, np.sin(xs), np.arctan(np.cos(xs)), np.full_like(xs, 0.2)))
    hist = drive_euler(ControllerCore(PARAMS, ROBOT), plan, (6.0, math.sin(6.0), 0.0), (0.0, 0.0, 2.0), 900)
    v = np.array([0.0] + [h[3] for h in hist])
    w = np.array([0.0] + [h[4] for h in hist])
    assert np.abs(v).max() <= PARAMS.cruise_speed_mps + 1e-9
    assert np.abs(w).max() <= ROBOT.max_angular_speed_radps + 1e-9
    assert np.abs(np.diff(v)).max() <= ROBOT.max_linear_accel_mps2 * DT_S + 1e-9
    assert np.abs(np.diff(w)).max() <= ROBOT.max_angular_accel_radps2 * DT_S + 1e-9
    assert {"rotate", "track"} <= {h[5] for h in hist}  # started 1.2 rad off the carrot: turned on the spot first


def test_it_stops_at_the_goal_within_5_cm_and_0_05_rad_and_stays_stopped():
    core = ControllerCore(PARAMS, ROBOT)
    goal = (4.0, 0.0, 0.8)
    hist = drive_euler(core, straight_plan(), goal, (0.0, 0.03, 0.0), 1500)
    x, y, yaw, v, w, mode = hist[-1]
    assert mode == "arrived" and v == 0.0 and w == 0.0
    assert math.hypot(x - goal[0], y - goal[1]) <= PARAMS.goal_tolerance_m
    assert abs(yaw - goal[2]) <= PARAMS.goal_yaw_tolerance_rad
    # a straight plan started 3 cm off is tracked within 5 cm
    assert max(abs(h[1]) for h in hist if h[5] == "track") < 0.05


def test_straight_drive_stays_within_limits_and_arrives_at_the_goal():
    goal = (5.0, 0.0, 0.0)
    final, log = drive_arcs(plan_through([(0, 0), (5, 0)], 0.0), goal, (0.0, 0.0, 0.0))
    check_limits(log)
    check_arrived(final, goal, log)
    assert max(r[3] for r in log) == pytest.approx(PARAMS.cruise_speed_mps, abs=1e-9)
    assert max(abs(r[1]) for r in log) < 0.02  # it stayed on the line


def test_l_shaped_drive_stays_within_limits_and_arrives_with_the_goal_heading():
    goal = (4.0, 4.0, math.pi / 2)
    final, log = drive_arcs(plan_through([(0, 0), (4, 0), (4, 4)], goal[2]), goal, (0.0, 0.0, 0.0))
    check_limits(log)
    check_arrived(final, goal, log)
    xy = np.array([r[:2] for r in log])
    # distance to the L (the x axis up to x = 4, then the line x = 4)
    to_first = np.hypot(np.maximum(xy[:, 0] - 4, 0) + np.maximum(-xy[:, 0], 0), xy[:, 1])
    to_second = np.hypot(xy[:, 0] - 4, np.maximum(-xy[:, 1], 0) + np.maximum(xy[:, 1] - 4, 0))
    assert np.minimum(to_first, to_second).max() < 0.5


def test_goal_heading_opposite_to_the_approach_is_reached_by_turning_in_place():
    goal = (3.0, 0.0, math.pi)
    final, log = drive_arcs(plan_through([(0, 0), (3, 0)], goal[2]), goal, (0.0, 0.0, 0.0))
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
    final, log = drive_arcs(plan, (-4.0, 0.0, math.pi), pose)
    first_track = next(i for i, r in enumerate(log) if r[5] == "track")
    assert all(r[3] == 0.0 for r in log[:first_track])
    assert abs(wrap_angle(log[first_track][2] - math.pi)) < PARAMS.rotate_in_place_rad
    check_limits(log)
    check_arrived(final, (-4.0, 0.0, math.pi), log)


def test_reeds_shepp_reverse_pieces_are_driven_backwards():
    xs = np.arange(0.0, 2.01, 0.1)
    fwd = np.column_stack((xs, np.zeros_like(xs), np.zeros_like(xs)))
    back = fwd[::-1][1:11]
    plan = np.vstack((fwd, back))  # out to x = 2 facing +x, then back to x = 1 still facing +x
    hist = drive_euler(ControllerCore(PARAMS, ROBOT), plan, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1500)
    v = np.array([h[3] for h in hist])
    assert v.max() > 0.2 and v.min() < -0.2
    assert max(h[0] for h in hist) > 1.9
    assert hist[-1][5] == "arrived" and abs(hist[-1][0] - 1.0) < PARAMS.goal_tolerance_m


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


def test_the_guard_stops_short_of_an_obstacle_the_plan_runs_through():
    wall = np.column_stack((np.full(21, 2.0), np.linspace(-0.5, 0.5, 21)))  # across the plan at x = 2
    core = ControllerCore(PARAMS, ROBOT)
    hist = drive_euler(core, straight_plan(), (4.0, 0.0, 0.0), (0.0, 0.0, 0.0), 600, wall)
    front = np.array([h[0] for h in hist]) + ROBOT.length_m / 2
    assert front.max() < 2.0 - PARAMS.guard_margin_m  # never touched, margin kept
    assert hist[-1][3] == 0.0 and hist[-1][5] == "track"  # stopped there, not arrived
    assert front.max() > 2.0 - PARAMS.guard_margin_m - PARAMS.guard_stop_gap_m - 0.1  # not stopped miles off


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


def test_the_guard_holds_a_turn_on_the_spot_that_would_sweep_a_corner_into_a_return():
    core = ControllerCore(PARAMS, ROBOT)
    # a return just beyond the front-left corner's reach when turning left, clear of the straight footprint
    corner = np.array([ROBOT.length_m / 2 - 0.05, ROBOT.width_m / 2 + 0.08])
    core.set_obstacles(corner[None])
    plan = np.column_stack((np.zeros(11), np.linspace(0, 1, 11), np.full(11, math.pi / 2)))  # goal to the left
    cmd = core.step((0.0, 0.0, 0.0), plan, (0.0, 1.0, math.pi / 2))
    assert cmd.mode == "rotate" and cmd.w == 0.0
    core.set_obstacles(np.zeros((0, 2)))
    assert core.step((0.0, 0.0, 0.0), plan, (0.0, 1.0, math.pi / 2)).w > 0
