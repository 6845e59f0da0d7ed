"""processes/controller/regulation.py: the lookahead, the curvature, proximity and approach
constraints, the turn on the spot, the speed and acceleration limits."""

from __future__ import annotations

import math

import pytest

from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.params import ControllerParams, RobotParams
from zenav.processes.controller.regulation import (
    approach_velocity_scaling,
    curvature_constraint,
    limited_command,
    lookahead_distance,
    proximity_constraint,
    rotate_to_heading,
)

ROBOT = RobotParams()
PARAMS = ControllerParams()


def test_the_lookahead_is_clipped_and_tight_curves_are_driven_slower():
    assert lookahead_distance(0.0, PARAMS) == PARAMS.lookahead_m
    assert lookahead_distance(10.0, PARAMS) == PARAMS.max_lookahead_m
    r = PARAMS.regulated_min_radius_m
    assert curvature_constraint(0.8, 1 / (2 * r), PARAMS) == 0.8
    assert curvature_constraint(0.8, 2 / r, PARAMS) == pytest.approx(max(0.4, PARAMS.min_regulated_speed_mps))


def test_approach_speed_allows_a_stop_within_half_the_deceleration_limit():
    p = PARAMS
    for remaining in (0.01, 0.1, 0.3, 1.0):
        v = approach_velocity_scaling(0.8, remaining, 2.0, p)
        assert v <= math.sqrt(2 * 0.5 * 2.0 * remaining) + p.min_approach_speed_mps / 2 + 1e-12
    assert approach_velocity_scaling(0.8, 5.0, 2.0, p) == 0.8


def test_speed_scales_with_the_clearance_below_the_proximity_threshold_down_to_the_floor():
    c = PARAMS.proximity_clearance_m
    assert proximity_constraint(0.8, c, PARAMS) == 0.8
    assert proximity_constraint(0.8, c / 2, PARAMS) == pytest.approx(max(0.4, PARAMS.min_regulated_speed_mps))
    assert proximity_constraint(0.8, -1.0, PARAMS) == PARAMS.min_regulated_speed_mps


def test_a_turn_on_the_spot_is_proportional_near_the_heading_and_can_stop_on_it_far_off():
    w = rotate_to_heading(0.01, PARAMS.heading_gain, ROBOT)
    assert w == pytest.approx(PARAMS.heading_gain * 0.01, abs=1e-15)
    far = rotate_to_heading(-3.0, PARAMS.heading_gain, ROBOT)
    assert far == pytest.approx(-math.sqrt(ROBOT.max_angular_accel_radps2 * 3.0), abs=1e-12)
    assert abs(far) <= ROBOT.max_angular_speed_radps


def test_a_command_moves_by_one_tick_of_acceleration_within_the_speed_limits():
    v, w = limited_command(10.0, -10.0, 0.0, 0.0, ROBOT)
    assert v == pytest.approx(ROBOT.max_linear_accel_mps2 * DT_S, abs=1e-15)
    assert w == pytest.approx(-ROBOT.max_angular_accel_radps2 * DT_S, abs=1e-15)
    v, _ = limited_command(10.0, 0.0, ROBOT.max_linear_speed_mps - 0.01, 0.0, ROBOT)
    assert v == pytest.approx(ROBOT.max_linear_speed_mps, abs=1e-15)
    assert limited_command(0.3, 0.2, 0.3, 0.2, ROBOT) == (0.3, 0.2)
