"""processes/controller/guard.py: the free arc length, the speed cap, the turn on the spot held, and
the obstacle points of a scan and of 3D returns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zenav.common.scenario.params import ControllerParams, RobotParams
from zenav.processes.controller.guard import (
    free_arc_length,
    guard_speed,
    guard_turn,
    points_in_height_band,
    scan_points_base,
)

ROBOT = RobotParams()
PARAMS = ControllerParams()


def test_free_arc_length_on_a_straight_line_is_the_gap_less_the_footprint():
    pts = np.array([[1.5, 0.0], [0.5, 3.0]])
    free = free_arc_length(pts, 0.0, 2.0, ROBOT.length_m, ROBOT.width_m, 0.05)
    assert free == pytest.approx(1.5 - ROBOT.length_m / 2 - 0.05, abs=0.051)
    assert free_arc_length(pts[1:], 0.0, 2.0, ROBOT.length_m, ROBOT.width_m, 0.05) == 2.0
    # on a left turn of radius 1 m the point straight ahead is passed by
    assert free_arc_length(pts[:1], 1.0, 1.0, ROBOT.length_m, ROBOT.width_m, 0.05) == 1.0


def test_the_speed_cap_stops_short_of_a_return_ahead_and_ignores_it_when_reversing():
    ahead = np.array([[1.5, 0.0]])
    free = free_arc_length(ahead, 0.0, PARAMS.guard_horizon_m, ROBOT.length_m, ROBOT.width_m, PARAMS.guard_margin_m)
    cap = guard_speed(ahead, 0.0, 1.0, PARAMS, ROBOT)
    assert cap == pytest.approx(math.sqrt(2 * ROBOT.max_linear_decel_mps2 * (free - PARAMS.guard_stop_gap_m)))
    assert guard_speed(ahead, 0.0, -1.0, PARAMS, ROBOT) == math.inf
    assert guard_speed(ahead * (-1.0, 1.0), 0.0, -1.0, PARAMS, ROBOT) == cap


def test_a_turn_on_the_spot_is_held_only_toward_a_return_its_corner_would_sweep():
    corner = np.array([[ROBOT.length_m / 2 - 0.05, ROBOT.width_m / 2 + 0.08]])  # front-left
    assert guard_turn(corner, 1.0, PARAMS, ROBOT) == 0.0
    assert guard_turn(np.zeros((0, 2)), 1.0, PARAMS, ROBOT) == 1.0
    assert guard_turn(corner, 0.0, PARAMS, ROBOT) == 0.0


def test_scan_returns_land_in_the_base_frame():
    pts = scan_points_base(np.array([1.0, np.inf, 0.05, 2.0]), -math.pi / 2, math.pi / 2, 0.1, 20.0, (0.3, 0.0))
    assert np.allclose(pts, [[0.3, -1.0], [-1.7, 0.0]])


def test_3d_returns_outside_the_height_band_are_dropped():
    xyz = np.array([[1.0, 0.0, 0.01], [2.0, 0.5, 0.2], [3.0, 0.0, 0.5]])
    assert np.array_equal(points_in_height_band(xyz, 0.05, 0.33), [[2.0, 0.5]])
