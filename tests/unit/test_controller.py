"""Controller core: regulated pure pursuit limits, stopping at the goal, the collision guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.params import ControllerParams, RobotParams
from zenav.processes.controller.shell import (ControllerCore, curvature_constraint, free_arc_length,
                                  lookahead_distance, scan_points_base, travel_directions)

ROBOT = RobotParams()
PARAMS = ControllerParams()


def straight_plan(x0=0.0, x1=4.0, y=0.0, clearance=1.0) -> np.ndarray:
    xs = np.arange(x0, x1 + 1e-9, 0.1)
    return np.column_stack((xs, np.full_like(xs, y), np.zeros_like(xs), np.full_like(xs, clearance)))


def drive(core, plan, goal, pose, ticks, world_points=None):
    """Unicycle integration of the commands (the robot does what it is told); the history."""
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


def test_commands_respect_the_speed_and_acceleration_limits():
    xs = np.linspace(0, 6, 61)
    plan = np.column_stack((xs, np.sin(xs), np.arctan(np.cos(xs)), np.full_like(xs, 0.2)))
    hist = drive(ControllerCore(PARAMS, ROBOT), plan, (6.0, math.sin(6.0), 0.0), (0.0, 0.0, 2.0), 900)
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
    hist = drive(core, straight_plan(), goal, (0.0, 0.03, 0.0), 1500)
    x, y, yaw, v, w, mode = hist[-1]
    assert mode == "arrived" and v == 0.0 and w == 0.0
    assert math.hypot(x - goal[0], y - goal[1]) <= PARAMS.goal_tolerance_m
    assert abs(yaw - goal[2]) <= PARAMS.goal_yaw_tolerance_rad
    # a straight plan started 3 cm off is tracked within 5 cm
    assert max(abs(h[1]) for h in hist if h[5] == "track") < 0.05


def test_the_guard_stops_short_of_an_obstacle_the_plan_runs_through():
    wall = np.column_stack((np.full(21, 2.0), np.linspace(-0.5, 0.5, 21)))  # across the plan at x = 2
    core = ControllerCore(PARAMS, ROBOT)
    hist = drive(core, straight_plan(), (4.0, 0.0, 0.0), (0.0, 0.0, 0.0), 600, wall)
    front = np.array([h[0] for h in hist]) + ROBOT.length_m / 2
    assert front.max() < 2.0 - PARAMS.guard_margin_m  # never touched, margin kept
    assert hist[-1][3] == 0.0 and hist[-1][5] == "track"  # stopped there, not arrived
    assert front.max() > 2.0 - PARAMS.guard_margin_m - PARAMS.guard_stop_gap_m - 0.1  # not stopped miles off


def test_free_arc_length_on_a_straight_line_is_the_gap_less_the_footprint():
    pts = np.array([[1.5, 0.0], [0.5, 3.0]])
    free = free_arc_length(pts, 0.0, 2.0, ROBOT.length_m, ROBOT.width_m, 0.05)
    assert free == pytest.approx(1.5 - ROBOT.length_m / 2 - 0.05, abs=0.051)
    assert free_arc_length(pts[1:], 0.0, 2.0, ROBOT.length_m, ROBOT.width_m, 0.05) == 2.0
    # on a left turn of radius 1 m the point straight ahead is passed by
    assert free_arc_length(pts[:1], 1.0, 1.0, ROBOT.length_m, ROBOT.width_m, 0.05) == 1.0


def test_regulation_rules():
    assert lookahead_distance(0.0, PARAMS) == PARAMS.lookahead_m
    assert lookahead_distance(10.0, PARAMS) == PARAMS.max_lookahead_m
    r = PARAMS.regulated_min_radius_m
    assert curvature_constraint(0.8, 1 / (2 * r), PARAMS) == 0.8
    assert curvature_constraint(0.8, 2 / r, PARAMS) == pytest.approx(max(0.4, PARAMS.min_regulated_speed_mps))


def test_reeds_shepp_reverse_pieces_are_driven_backwards():
    xs = np.arange(0.0, 2.01, 0.1)
    fwd = np.column_stack((xs, np.zeros_like(xs), np.zeros_like(xs)))
    back = fwd[::-1][1:11]
    plan = np.vstack((fwd, back))  # out to x = 2 facing +x, then back to x = 1 still facing +x
    assert set(travel_directions(plan)) == {1.0, -1.0}
    hist = drive(ControllerCore(PARAMS, ROBOT), plan, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1500)
    v = np.array([h[3] for h in hist])
    assert v.max() > 0.2 and v.min() < -0.2
    assert max(h[0] for h in hist) > 1.9
    assert hist[-1][5] == "arrived" and abs(hist[-1][0] - 1.0) < PARAMS.goal_tolerance_m


def test_scan_returns_land_in_the_base_frame():
    pts = scan_points_base(np.array([1.0, np.inf, 0.05, 2.0]), -math.pi / 2, math.pi / 2, 0.1, 20.0, (0.3, 0.0))
    assert np.allclose(pts, [[0.3, -1.0], [-1.7, 0.0]])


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
