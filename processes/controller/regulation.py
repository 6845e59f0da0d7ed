"""The regulation rules of regulated pure pursuit, each a pure function named as Nav2 names it:
the lookahead grows with speed; speed drops on tight curves, near obstacles and on the approach to
a stop; turns on the spot are rate-limited to stop on their heading; every command is bounded by
the robot's speed and acceleration limits. Speeds in [m/s], rates in [rad/s], lengths in [m].
"""

from __future__ import annotations

import math

import numpy as np

from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.params import ControllerParams, RobotParams


def lookahead_distance(v: float, p: ControllerParams) -> float:
    """Nav2 getLookAheadDistance: |v| * lookahead_time_s, clipped to [lookahead_m, max_lookahead_m]."""
    return float(np.clip(abs(v) * p.lookahead_time_s, p.lookahead_m, p.max_lookahead_m))


def curvature_constraint(v: float, curvature: float, p: ControllerParams) -> float:
    """Nav2 curvatureConstraint: slower on curves tighter than regulated_min_radius_m."""
    radius = abs(1.0 / curvature) if curvature != 0 else math.inf
    if radius < p.regulated_min_radius_m:
        return max(v * radius / p.regulated_min_radius_m, p.min_regulated_speed_mps)
    return v


def proximity_constraint(v: float, clearance_m: float, p: ControllerParams) -> float:
    """Nav2 costConstraint, with the plan's clearance as the distance to obstacles."""
    if clearance_m < p.proximity_clearance_m:
        return max(v * max(clearance_m, 0.0) / p.proximity_clearance_m, p.min_regulated_speed_mps)
    return v


def approach_velocity_scaling(v: float, remaining_m: float, decel_mps2: float, p: ControllerParams) -> float:
    """Nav2 approachVelocityScaling, and never faster than a stop within half the deceleration limit."""
    if remaining_m < p.approach_distance_m:
        v = max(v * remaining_m / p.approach_distance_m, p.min_approach_speed_mps)
    return min(v, math.sqrt(2 * 0.5 * decel_mps2 * max(remaining_m, 0.0)) + p.min_approach_speed_mps * 0.5)


def rotate_to_heading(err_rad: float, heading_gain: float, r: RobotParams) -> float:
    """Nav2 rotateToHeading's role: the yaw rate [rad/s] of a turn on the spot toward a heading
    err_rad away, proportional to it, and slow enough to stop on the heading within half the
    angular acceleration limit."""
    w = heading_gain * err_rad
    w_stop = math.sqrt(2 * 0.5 * r.max_angular_accel_radps2 * abs(err_rad))
    return math.copysign(min(abs(w), w_stop, r.max_angular_speed_radps), err_rad)


def limited_command(v: float, w: float, v_prev: float, w_prev: float, r: RobotParams) -> tuple[float, float]:
    """The command (v, w) clipped to the robot's speed limits, then moved from the last command
    (v_prev, w_prev) by at most one tick of the acceleration limits."""
    v = float(np.clip(v, -r.max_linear_speed_mps, r.max_linear_speed_mps))
    w = float(np.clip(w, -r.max_angular_speed_radps, r.max_angular_speed_radps))
    dv = r.max_linear_accel_mps2 * DT_S
    dw = r.max_angular_accel_radps2 * DT_S
    return v_prev + float(np.clip(v - v_prev, -dv, dv)), w_prev + float(np.clip(w - w_prev, -dw, dw))
