"""processes/sim/core.py: the differential drive's limits and wheel speeds; SimCore physics and contacts."""

import dataclasses

import numpy as np
import pytest

from zenav.common.scenario import load as sc
from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.params import RobotParams
from zenav.processes.sim.core import DiffDrive, SimCore

ZERO_NOISE = {"noise.profile": "none"}


def test_diff_drive_limit_respects_speed_and_rate_limits_over_random_commands():
    robot = dataclasses.replace(RobotParams(), max_linear_accel_mps2=1.0, max_linear_decel_mps2=3.0)
    drive = DiffDrive(robot)
    rng = np.random.default_rng(0)
    v_prev, w_prev = 0.0, 0.0
    for _ in range(5000):
        v_cmd, w_cmd = rng.uniform(-4, 4), rng.uniform(-6, 6)
        v, w = drive.limit(v_cmd, w_cmd, DT_S)
        assert (v, w) == (drive.v, drive.w)
        assert abs(v) <= robot.max_linear_speed_mps + 1e-12
        assert abs(w) <= robot.max_angular_speed_radps + 1e-12
        assert abs(w - w_prev) <= robot.max_angular_accel_radps2 * DT_S + 1e-12
        speeding_up = abs(v) > abs(v_prev) + 1e-12 and v * v_prev >= 0
        limit = robot.max_linear_accel_mps2 if speeding_up else robot.max_linear_decel_mps2
        assert abs(v - v_prev) <= limit * DT_S + 1e-12
        v_prev, w_prev = v, w


def test_diff_drive_reaches_a_command_at_the_acceleration_limit_and_stops_at_the_deceleration_limit():
    robot = dataclasses.replace(RobotParams(), max_linear_accel_mps2=1.0, max_linear_decel_mps2=3.0)
    drive = DiffDrive(robot)
    v = [drive.limit(1.5, 0.0, DT_S)[0] for _ in range(95)]
    assert v[0] == pytest.approx(1.0 * DT_S, abs=1e-15)
    assert v[88] == pytest.approx(89 / 60, abs=1e-9)  # 1 m/s^2 for 89 ticks
    assert v[89] == pytest.approx(1.5, abs=1e-9) and v[-1] == 1.5
    down = [drive.limit(0.0, 0.0, DT_S)[0] for _ in range(35)]
    assert down[0] == pytest.approx(1.5 - 3.0 * DT_S, abs=1e-12)  # braking uses the deceleration limit
    assert down[28] == pytest.approx(1.5 - 29 * 3.0 * DT_S, abs=1e-9)
    assert down[29] == pytest.approx(0.0, abs=1e-9) and down[-1] == 0.0
    assert drive.limit(10.0, 10.0, 100.0) == (robot.max_linear_speed_mps, robot.max_angular_speed_radps)


def test_wheel_speeds_follow_the_differential_drive_formula():
    robot = RobotParams()
    L, R = robot.wheel_separation_m, robot.wheel_radius_m
    rng = np.random.default_rng(1)
    for v, w in rng.uniform(-2, 2, (100, 2)):
        drive = DiffDrive(robot, v=float(v), w=float(w))
        left, right = drive.wheel_speeds()
        assert right == pytest.approx((2 * v + w * L) / (2 * R), abs=1e-12)
        assert left == pytest.approx((2 * v - w * L) / (2 * R), abs=1e-12)
        # the rim speeds average to v and differ by w L
        assert R * (left + right) / 2 == pytest.approx(v, abs=1e-12)
        assert R * (right - left) == pytest.approx(w * L, abs=1e-12)


@pytest.fixture(scope="module")
def default_zero_noise():
    return sc.load("default", overrides=ZERO_NOISE)


def test_sim_core_starts_at_the_scenario_start_pose(default_zero_noise):
    core = SimCore(default_zero_noise, np.random.default_rng(0))
    truth = core.ground_truth()
    assert truth[:2] == pytest.approx(default_zero_noise.start_pose[:2], abs=1e-9)
    assert np.array_equal(core.odom[:3], np.array(default_zero_noise.start_pose))
    assert core.substeps * core.model.opt.timestep == pytest.approx(DT_S, rel=1e-9)


def test_standing_still_with_zero_noise_odometry_equals_ground_truth(default_zero_noise):
    core = SimCore(default_zero_noise, np.random.default_rng(0))
    for _ in range(120):
        core.step(0.0, 0.0)
        frame = core.sense(with_scan=False)
        assert np.allclose(frame.odom[:3], frame.ground_truth[:3], atol=1e-6)
    assert core.collisions == []


def test_driving_straight_with_zero_noise_keeps_odometry_on_the_line(default_zero_noise):
    # matched drives: a gain mismatch (robot.motor_gain_mismatch) curves the robot, as it should
    scenario = sc.load("default", overrides={**ZERO_NOISE, "robot.motor_gain_mismatch": 0.0})
    core = SimCore(scenario, np.random.default_rng(0))
    y0 = default_zero_noise.start_pose[1]
    for _ in range(120):
        core.step(1.0, 0.0)
        frame = core.sense(with_scan=False)
        assert abs(frame.odom[1] - y0) < 1e-6 and abs(frame.odom[2]) < 1e-6
        assert abs(frame.ground_truth[1] - y0) < 1e-3 and abs(frame.ground_truth[2]) < 1e-3
    assert frame.ground_truth[0] - default_zero_noise.start_pose[0] > 1.5  # it really drove
    assert frame.ground_truth[3] == pytest.approx(1.0, abs=0.01)
    assert core.collisions == []


def test_a_scan_sees_the_shelf_ahead_at_its_distance(default_zero_noise):
    scenario = sc.load("default", overrides={**ZERO_NOISE, "start": [1.5, 1.5, 90.0]})
    core = SimCore(scenario, np.random.default_rng(0))
    scan = core.sense(with_scan=True).scan
    ahead = int(np.argmin(np.abs(core.scan_angles)))
    mount_x = scenario.sensors.lidar2d.mount_xyz_m[0]
    # the shelf's south face is at y = 3.0; the LiDAR sits mount_x ahead of base_link
    assert scan[ahead] == pytest.approx(3.0 - 1.5 - mount_x, abs=0.01)


def test_driving_into_a_shelf_reports_a_collision_with_its_geom():
    scenario = sc.load("default", overrides={**ZERO_NOISE, "start": [1.5, 1.5, 90.0]})
    core = SimCore(scenario, np.random.default_rng(0))
    new = []
    for _ in range(150):
        new += core.step(1.0, 0.0)
    assert "shelf_0" in new
    assert [name for _, name in core.collisions].count("shelf_0") == 1  # one touch, one event
    tick, name = core.collisions[0]
    assert name == "shelf_0"
    # front of the chassis (0.365 m ahead of base_link) at the shelf face y = 3.0 when it hit
    assert 0.5 < tick * DT_S < 2.5
    assert core.ground_truth()[1] + scenario.robot.length_m / 2 == pytest.approx(3.0, abs=0.05)
