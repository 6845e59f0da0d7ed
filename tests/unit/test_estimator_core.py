"""processes/estimator/core.py: the EKF's tick against the sequence written out, consider updates,
the zero-velocity update, gating and sensor health, bias learning, pose and velocity modes, dead
reckoning and odometry only, and the covariances in ROS's layout."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from zenav.common.geometry import wrap_angle
from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.params import EkfParams
from zenav.common.geometry import compose
from zenav.processes.estimator.core import EstimatorCore, checkpoint, odometry_covariances, resumed
from zenav.processes.estimator.ekf import (
    BIAS,
    H_GYRO,
    H_ODOM_RATES,
    N_STATE,
    unicycle,
    unicycle_jacobian,
)


def settled_core(params=None, ticks: int = 30) -> EstimatorCore:
    """A core that has stood still, odometry and gyro reading zero, for `ticks` ticks."""
    core = EstimatorCore(params or EkfParams(), (0.0, 0.0, 0.0))
    for _ in range(ticks):
        core.step(np.zeros(5), 0.0, (0.0, 0.0))
    return core


def test_one_core_step_equals_the_sequence_written_out():
    """The core's tick: rates predicted (random walk), odometry (v, w) then gyro fused, pose moved."""
    p = EkfParams()
    core = EstimatorCore(p, (1.0, 2.0, 0.3))
    core.step(np.array([1.0, 2.0, 0.3, 0.0, 0.0]), 0.0, None)
    x, P = core.ekf.x.copy(), core.ekf.P.copy()
    odom = np.array([1.0, 2.0, 0.3, 0.5, 0.1])
    core.step(odom, 0.12, (0.5, 0.1))
    P = P + np.diag([0, 0, 0, p.q_v_m2ps3, p.q_w_rad2ps3, p.q_bias_rad2ps3]) * DT_S
    for z, H, R in ((odom[3:], H_ODOM_RATES, core.R_odom_rates(0.5, 0.1)),
                    (np.array([0.12]), H_GYRO, np.array([[p.gyro_sigma_radps**2]]))):
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (z - H @ x)
        P = (np.eye(N_STATE) - K @ H) @ P
    F = unicycle_jacobian(x, DT_S)
    x = unicycle(x, DT_S)
    q_xy = p.q_xy_m2ps + p.q_xy_per_m_m2pm * abs(x[3])  # per second, and per metre driven
    P = F @ P @ F.T + np.diag([q_xy, q_xy, p.q_yaw_rad2ps, 0, 0, 0]) * DT_S
    assert np.allclose(core.ekf.x, x, atol=1e-12, rtol=0)
    assert np.allclose(core.ekf.P, P, atol=1e-12, rtol=0)


def test_rate_updates_leave_the_pose_alone_and_P_is_the_joseph_covariance_of_that_gain():
    """After driving, the pose is correlated with the rates and the bias; a rate update must still
    not move it (consider states), and P must be the exact covariance of the zeroed gain."""
    p = EkfParams()
    core = EstimatorCore(p, (0.0, 0.0, 0.0))
    for k in range(300):
        core.step(np.array([0, 0, 0, 0.8, 0.3]), 0.3 + 0.002, (0.8, 0.3))
    ekf = core.ekf
    assert abs(ekf.P[1, BIAS]) > 1e-7  # the pose does depend on the bias by now
    x, P = ekf.x.copy(), ekf.P.copy()
    R = np.array([[p.gyro_sigma_radps**2]])
    z = H_GYRO @ x + 0.02
    ekf.update(z, H_GYRO, R, consider=(0, 1, 2))
    assert np.array_equal(ekf.x[:3], x[:3])
    assert ekf.x[BIAS] != x[BIAS]
    K = P @ H_GYRO.T / (H_GYRO @ P @ H_GYRO.T + R)[0, 0]
    K[:3] = 0.0
    A = np.eye(N_STATE) - K @ H_GYRO
    assert np.allclose(ekf.P, A @ P @ A.T + K @ R @ K.T, atol=1e-15, rtol=1e-9)
    np.linalg.cholesky(ekf.P)


def test_at_rest_the_gyro_bias_is_read_off_the_gyro():
    """Zero-velocity update: with both encoders still the chassis is not turning."""
    rng = np.random.default_rng(5)
    bias = 0.003
    core = EstimatorCore(EkfParams(), (0.0, 0.0, 0.0))
    for _ in range(int(20 / DT_S)):
        core.step(np.zeros(5), bias + rng.normal(0, EkfParams().gyro_sigma_radps), (0.0, 0.0))
    # 1200 gyro samples of 0.01 rad/s: the mean is good to 0.0003 (1 sigma)
    assert core.ekf.x[BIAS] == pytest.approx(bias, abs=0.001)
    assert abs(core.ekf.x[2]) < 1e-3  # and the heading did not wander with the biased gyro
    off = EstimatorCore(dataclasses.replace(EkfParams(), odom_w_sigma_at_rest_radps=0.0), (0.0, 0.0, 0.0))
    for _ in range(int(20 / DT_S)):
        off.step(np.zeros(5), bias + rng.normal(0, EkfParams().gyro_sigma_radps), (0.0, 0.0))
    assert abs(off.ekf.x[BIAS] - bias) > 2 * abs(core.ekf.x[BIAS] - bias)


def test_gating_rejects_a_5_sigma_odometry_jump_counts_it_and_leaves_the_state_alone():
    p = EkfParams()
    core = settled_core(p)
    # the innovation sigma of odometry's v at the next tick: P_vv grown by one tick, plus R_v
    sigma = math.sqrt(core.ekf.P[3, 3] + p.q_v_m2ps3 * DT_S + p.odom_v_sigma_mps**2)
    assert 5**2 > chi2.ppf(p.gate_probability, df=2)
    _, report = core.step(np.array([0.0, 0.0, 0.0, 5 * sigma, 0.0]), 0.0, (0.0, 0.0))
    assert report.rejected == ["odom"]
    assert core.health["odom"].rejected == 1 and core.health["gyro"].rejected == 0
    assert abs(core.ekf.x[3]) < 1e-9  # the jump did not move the estimate
    assert core.stats()["odom_rejected"] == 1
    _, report = core.step(np.array([0.0, 0.0, 0.0, 2 * sigma, 0.0]), 0.0, (0.0, 0.0))
    assert report.rejected == [] and core.health["odom"].rejected == 1
    assert core.ekf.x[3] > 0.1 * sigma


def test_a_silent_odometry_is_flagged_the_filter_predicts_and_recovers():
    p = EkfParams()
    core = EstimatorCore(p, (0.0, 0.0, 0.0))
    for _ in range(60):
        core.step(np.array([0.0, 0.0, 0.0, 0.5, 0.0]), 0.0, None)
    v = core.ekf.x[3]
    x_before = core.ekf.x[0]
    silent_ticks = round(p.silent_after_s / DT_S)
    flagged = []
    for k in range(2 * silent_ticks):
        _, report = core.step(None, 0.0, None)
        flagged += [(k, s) for s in report.went_silent]
    assert flagged == [(silent_ticks - 1, "odom")]
    assert core.health["odom"].missing == 2 * silent_ticks and core.health["odom"].silent
    # predicting only: the pose moved on at the speed last estimated, and its covariance grew
    assert core.ekf.x[0] - x_before == pytest.approx(v * 2 * silent_ticks * DT_S, rel=0.05)
    _, report = core.step(np.array([0.0, 0.0, 0.0, 0.5, 0.0]), 0.0, None)
    assert report.recovered == ["odom"] and not core.health["odom"].silent
    assert core.stats()["odom_silent_episodes"] == 1


def test_nan_odometry_is_not_fused_counted_missing_and_flagged_silent_then_recovered():
    p = EkfParams()
    core = settled_core(p, ticks=5)
    before = core.odom_only.copy()
    silent_after = max(1, round(p.silent_after_s / DT_S))
    went = []
    for k in range(silent_after):
        states, report = core.step(np.array([math.nan, 0.0, 0.0, 0.0, 0.0]), 0.0, (0.0, 0.0))
        went += report.went_silent
        assert np.all(np.isfinite(states["ekf"][0]))
    assert went == ["odom"]
    assert core.health["odom"].missing == silent_after and core.health["odom"].silent
    assert np.array_equal(core.odom_only, before)
    _, report = core.step(np.zeros(5), 0.0, (0.0, 0.0))
    assert report.recovered == ["odom"] and not core.health["odom"].silent


def test_a_nan_gyro_is_not_fused_but_counted_missing():
    core = settled_core(ticks=5)
    states, _ = core.step(np.zeros(5), float("nan"), None)
    assert np.all(np.isfinite(states["ekf"][0])) and core.health["gyro"].missing == 1


def test_a_constant_gyro_bias_is_learned_to_10_percent_in_60_s_of_driving():
    rng = np.random.default_rng(7)
    bias = 0.01  # [rad/s]
    # the test's sensors: white odometry rates (0.01 m/s, 0.01 rad/s) and gyro (0.01 rad/s)
    p = dataclasses.replace(EkfParams(), odom_v_sigma_mps=0.01, odom_w_sigma_radps=0.01, odom_w_sigma_per_radps=0.0,
                            odom_w_sigma_per_mps=0.0, init_bias_sigma_radps=0.02)
    core = EstimatorCore(p, (0.0, 0.0, 0.0))
    truth = np.zeros(6)
    gyro_yaw = 0.0
    for k in range(int(60 / DT_S)):
        truth[3], truth[4] = 0.8, 0.4 * math.sin(2 * math.pi * k * DT_S / 20)  # [m/s], [rad/s] weaving
        truth = unicycle(truth, DT_S)
        odom = np.array([0, 0, 0, truth[3] + rng.normal(0, 0.01), truth[4] + rng.normal(0, 0.01)])
        gyro = truth[4] + bias + rng.normal(0, 0.01)
        gyro_yaw += gyro * DT_S
        core.step(odom, gyro, None)
    assert core.ekf.x[BIAS] == pytest.approx(bias, rel=0.1)
    # integrating the biased gyro would be 0.6 rad off by now; the filter's heading is not
    assert abs(wrap_angle(gyro_yaw - truth[2])) > 0.5
    assert abs(wrap_angle(core.ekf.x[2] - truth[2])) < 0.05


def test_pose_mode_follows_the_odometry_heading_across_pi():
    core = EstimatorCore(dataclasses.replace(EkfParams(), odom_mode="pose"), (0.0, 0.0, math.pi - 0.05))
    yaw = math.pi - 0.05
    for _ in range(120):  # turning at 1 rad/s through +pi
        yaw = wrap_angle(yaw + 1.0 * DT_S)
        states, _ = core.step(np.array([0.0, 0.0, yaw, 0.0, 1.0]), 1.0, None)
    assert abs(wrap_angle(states["ekf"][0][2] - yaw)) < 0.01
    assert core.health["odom"].rejected == 0


def test_pose_mode_fuses_odometry_heading_across_pi():
    params = EkfParams(odom_mode="pose")
    core = EstimatorCore(params, (0.0, 0.0, 3.1))
    for _ in range(20):
        states, report = core.step(np.array([0.0, 0.0, -3.1, 0.0, 0.0]), 0.0, (0.0, 0.0))
        assert report.rejected == []
    yaw = states["ekf"][0][2]
    # pulled from 3.1 through pi toward -3.1, never the long way round through 0
    assert abs(wrap_angle(yaw - 3.1)) < 2 * math.pi - 6.2 + 1e-9
    assert wrap_angle(yaw - 3.1) > 0.01


def test_velocity_mode_tracks_a_turning_drive_better_than_integrating_odometry():
    rng = np.random.default_rng(4)
    core = EstimatorCore(EkfParams(), (0.0, 0.0, 0.0))
    truth, odom_pose = np.zeros(6), np.zeros(6)
    for k in range(1200):
        truth[3], truth[4] = 0.6, 0.3
        truth = unicycle(truth, DT_S)
        # odometry's yaw rate reads 5 % high in turns (scrub); the gyro is white
        meas = np.array([truth[3] + rng.normal(0, 0.01), 1.05 * truth[4] + rng.normal(0, 0.01)])
        odom_pose[3:5] = meas
        odom_pose = unicycle(odom_pose, DT_S)
        states, _ = core.step(np.r_[odom_pose[:3], meas], truth[4] + rng.normal(0, 0.01), None)
    ekf_err = abs(wrap_angle(states["ekf"][0][2] - truth[2]))
    odom_err = abs(wrap_angle(odom_pose[2] - truth[2]))
    assert odom_err > 0.2 and ekf_err < odom_err / 5


def test_ekf_tracks_noisy_rates_from_rest_in_velocity_mode():
    rng = np.random.default_rng(4)
    core = EstimatorCore(EkfParams(), (0.0, 0.0, 0.0))
    truth = np.zeros(N_STATE)  # starts at rest, as the filter assumes
    for k in range(600):
        if k:
            truth[3:5] = np.minimum(truth[3:5] + DT_S * np.array([1.0, 0.5]), [0.6, 0.3])
            truth = unicycle(truth, DT_S)
        odom = np.array([0, 0, 0, truth[3] + rng.normal(0, 0.02), truth[4] + rng.normal(0, 0.02)])
        states, report = core.step(odom, truth[4] + rng.normal(0, 0.01), None)
        assert report.rejected == []
    x, P = states["ekf"]
    assert np.linalg.norm(x[:2] - truth[:2]) < 0.1
    assert abs(wrap_angle(x[2] - truth[2])) < 0.05
    assert abs(x[3] - 0.6) < 0.05 and abs(x[4] - 0.3) < 0.02
    assert x.shape == (5,) and P.shape == (5, 5)


def test_dead_reckoning_integrates_a_constant_straight_command_exactly():
    core = EstimatorCore(EkfParams(), (1.0, 2.0, 0.3))
    v, n = 0.8, 600
    core.step(np.array([1.0, 2.0, 0.3, 0.0, 0.0]), 0.0, None)  # tick 0: nothing commanded yet
    assert np.array_equal(core.dead_reckoning[:3], [1.0, 2.0, 0.3])
    for _ in range(n):
        states, _ = core.step(np.array([1.0, 2.0, 0.3, 0.0, 0.0]), 0.0, (v, 0.0))
    x, P = states["dead_reckoning"]
    t = n * DT_S
    assert x[0] == pytest.approx(1.0 + v * t * math.cos(0.3), abs=1e-12)
    assert x[1] == pytest.approx(2.0 + v * t * math.sin(0.3), abs=1e-12)
    assert x[2] == pytest.approx(0.3, abs=1e-15)
    assert (x[3], x[4]) == (v, 0.0)
    assert x.shape == (5,) and not P.any()


def test_dead_reckoning_follows_the_exact_arc_of_a_constant_turning_command():
    x0, y0, yaw0 = 1.0, 2.0, 0.3
    v, w, n = 0.8, 0.5, 600
    core = EstimatorCore(EkfParams(), (x0, y0, yaw0))
    core.step(np.zeros(5), 0.0, None)
    for _ in range(n):
        core.step(np.zeros(5), 0.0, (v, w))
    t = n * DT_S
    arc = np.array([x0 + v / w * (math.sin(yaw0 + w * t) - math.sin(yaw0)),
                    y0 - v / w * (math.cos(yaw0 + w * t) - math.cos(yaw0))])
    # midpoint rule: each step's chord is v dt instead of (2 v / w) sin(w dt / 2), so the arc is
    # matched to second order, (w dt)^2 / 24 of the path length
    bound = v * t * (w * DT_S) ** 2 / 24
    assert np.linalg.norm(core.dead_reckoning[:2] - arc) <= 1.01 * bound + 1e-12
    assert bound < 1e-4
    assert core.dead_reckoning[2] == pytest.approx(wrap_angle(yaw0 + w * t), abs=1e-12)


def test_dead_reckoning_ignores_odometry_and_odom_only_passes_it_through():
    core = EstimatorCore(EkfParams(), (0.0, 0.0, 0.0))
    odom = np.array([5.0, -1.0, 0.2, 0.1, 0.05])
    states, _ = core.step(odom, 0.0, (0.0, 0.0))
    assert np.array_equal(states["odom_only"][0], odom)
    assert np.array_equal(states["dead_reckoning"][0], np.zeros(5))


def test_odometry_covariances_place_x_y_yaw_and_v_w_in_ros_order():
    P = np.arange(25.0).reshape(5, 5)
    pose, twist = odometry_covariances(P)
    pose, twist = pose.reshape(6, 6), twist.reshape(6, 6)
    assert pose[0, 0] == P[0, 0] and pose[0, 5] == P[0, 2] and pose[5, 5] == P[2, 2]
    assert pose[1, 5] == P[1, 2] and pose[2, 2] == 0
    assert twist[0, 0] == P[3, 3] and twist[0, 5] == P[3, 4] and twist[5, 5] == P[4, 4]
    assert twist[1, 1] == 0


def test_a_restarted_estimator_resumes_in_its_frame_moved_by_the_odometry_since_its_checkpoint():
    core = EstimatorCore(EkfParams(), (1.0, 2.0, 0.3))
    odom = np.array([1.0, 2.0, 0.3, 0.0, 0.0])
    for k in range(120):  # a turning drive; the odometry's own frame drifts away from the EKF's
        odom = np.array([*compose(tuple(odom[:3]), (0.8 * DT_S, 0.0, 0.2 * DT_S)), 0.8, 0.2])
        core.step(odom, 0.2 + 0.001, (0.8, 0.2))
    core.ekf.x[:3] += (0.05, -0.03, 0.01)  # as if the EKF and the odometry disagreed by then
    saved, odom_then = checkpoint(core, odom), odom.copy()
    odom_now = np.array([*compose(tuple(odom[:3]), (0.4, 0.1, 0.25)), 0.8, 0.2])
    back = resumed(EkfParams(), saved, odom_now)
    moved = compose(tuple(core.ekf.x[:3]), (0.4, 0.1, 0.25))
    assert np.allclose(back.ekf.x[:3], moved, atol=1e-12)
    assert np.allclose(back.dead_reckoning[:3], compose(tuple(core.dead_reckoning[:3]), (0.4, 0.1, 0.25)), atol=1e-12)
    assert back.ekf.x[5] == core.ekf.x[5] and back.ekf.x[3] == core.ekf.x[3]  # bias and rates kept
    assert np.array_equal(back.odom_only, odom_now) and not np.allclose(back.ekf.x[:3], odom_now[:3])
    assert np.allclose(odom_then[:3], saved["odom"])
