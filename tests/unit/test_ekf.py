"""processes/estimator/shell.py (EKF over [x, y, yaw, v, w, b_g]) and common/evaluation/nees.py."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from zenav.common.protocol.clock import DT_S
from zenav.common.geometry import wrap_angle
from zenav.common.evaluation.nees import average_band, integrated_autocorrelation_time, nees_series, nees_summary
from zenav.common.scenario.params import EkfParams
from zenav.processes.estimator.shell import (BIAS, H_GYRO, H_ODOM_RATES, H_POSE, N_STATE, Ekf, EstimatorCore, unicycle,
                                 unicycle_jacobian)


def test_unicycle_jacobian_matches_a_central_finite_difference():
    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(100):
        x = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-3, 3),
                      rng.uniform(-0.1, 0.1)])
        F = unicycle_jacobian(x, DT_S)
        numeric = np.empty((N_STATE, N_STATE))
        for j in range(N_STATE):
            e = np.zeros(N_STATE)
            e[j] = eps
            diff = unicycle(x + e, DT_S) - unicycle(x - e, DT_S)
            diff[2] = wrap_angle(diff[2])
            numeric[:, j] = diff / (2 * eps)
        assert np.allclose(F, numeric, atol=1e-8, rtol=0)


def test_gyro_update_matches_a_hand_worked_step():
    # x = [0, 0, 0, 1, 0.2, 0.01], P diagonal: P_ww = 0.04, P_bb = 0.0001, R = 0.0001; gyro z = 0.25.
    # H = [0 0 0 0 1 1]: y = 0.25 - (0.2 + 0.01) = 0.04; S = 0.04 + 0.0001 + 0.0001 = 0.0402;
    # K = P H^T / S = (0, 0, 0, 0, 0.04, 0.0001) / 0.0402.
    x = np.array([0.0, 0.0, 0.0, 1.0, 0.2, 0.01])
    P = np.diag([1e-4, 1e-4, 1e-4, 1e-2, 0.04, 1e-4])
    ekf = Ekf(x, P)
    u = ekf.update(np.array([0.25]), H_GYRO, np.array([[1e-4]]))
    assert u.accepted
    assert u.y[0] == pytest.approx(0.04, abs=1e-15)
    assert u.S[0, 0] == pytest.approx(0.0402, abs=1e-15)
    assert u.mahalanobis2 == pytest.approx(0.04**2 / 0.0402, rel=1e-12)
    k_w, k_b = 0.04 / 0.0402, 1e-4 / 0.0402
    assert ekf.x[4] == pytest.approx(0.2 + k_w * 0.04, abs=1e-14)
    assert ekf.x[5] == pytest.approx(0.01 + k_b * 0.04, abs=1e-14)
    assert np.array_equal(ekf.x[:4], x[:4])
    # Joseph = (I - K H) P for the optimal gain: P_ww' = P_ww (1 - k_w), P_wb' = -k_w P_bb
    assert ekf.P[4, 4] == pytest.approx(0.04 * (1 - k_w), abs=1e-14)
    assert ekf.P[5, 5] == pytest.approx(1e-4 * (1 - k_b), abs=1e-14)
    assert ekf.P[4, 5] == pytest.approx(-k_w * 1e-4, abs=1e-14)
    assert ekf.P[4, 5] == ekf.P[5, 4]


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


def test_joseph_update_keeps_P_symmetric_positive_definite_over_random_steps():
    rng = np.random.default_rng(3)
    ekf = Ekf(np.array([0.0, 0.0, 0.0, 0.5, 0.1, 0.0]), np.eye(N_STATE) * 1e-4)
    models = [(H_POSE, (2,)), (H_ODOM_RATES, ()), (H_GYRO, ())]
    for _ in range(2000):
        F = unicycle_jacobian(ekf.x, DT_S)
        ekf.predict(lambda x: unicycle(x, DT_S), F, np.diag([1e-6, 1e-6, 1e-6, 0.05, 0.05, 1e-9]))
        H, rows = models[rng.integers(3)]
        sigma = 10.0 ** rng.uniform(-6, 0, len(H))
        ekf.update(H @ ekf.x + rng.normal(0, sigma), H, np.diag(sigma**2), angle_rows=rows)
        assert np.array_equal(ekf.P, ekf.P.T)
        np.linalg.cholesky(ekf.P)  # raises unless positive definite


def _at_rest(core: EstimatorCore, n: int) -> None:
    for _ in range(n):
        core.step(np.zeros(5), 0.0, (0.0, 0.0))


def test_gating_rejects_a_5_sigma_odometry_jump_counts_it_and_leaves_the_state_alone():
    p = EkfParams()
    core = EstimatorCore(p, (0.0, 0.0, 0.0))
    _at_rest(core, 30)
    sigma = math.sqrt(core.ekf.P[3, 3] + p.q_v_m2ps3 * DT_S + p.odom_v_sigma_mps**2)
    assert 5**2 > chi2.ppf(p.gate_probability, df=2)
    _, report = core.step(np.array([0.0, 0.0, 0.0, 5 * sigma, 0.0]), 0.0, (0.0, 0.0))
    assert report.rejected == ["odom"]
    assert core.health["odom"].rejected == 1 and core.health["gyro"].rejected == 0
    assert abs(core.ekf.x[3]) < 1e-9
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
        states, report = core.step(None, 0.0, None)
        flagged += [(k, s) for s in report.went_silent]
    assert flagged == [(silent_ticks - 1, "odom")]
    assert core.health["odom"].missing == 2 * silent_ticks and core.health["odom"].silent
    # predicting only: the pose moved on at the speed last estimated, and its covariance grew
    assert core.ekf.x[0] - x_before == pytest.approx(v * 2 * silent_ticks * DT_S, rel=0.05)
    _, report = core.step(np.array([0.0, 0.0, 0.0, 0.5, 0.0]), 0.0, None)
    assert report.recovered == ["odom"] and not core.health["odom"].silent
    assert core.stats()["odom_silent_episodes"] == 1


def test_a_nan_gyro_is_not_fused_but_counted_missing():
    core = EstimatorCore(EkfParams(), (0.0, 0.0, 0.0))
    _at_rest(core, 5)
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


def test_angle_residual_is_wrapped_across_pi_and_the_estimate_crosses_it():
    P = np.diag([0.01, 0.01, 0.03, 0.01, 0.01, 1e-6])
    ekf = Ekf(np.array([0.0, 0.0, 3.1, 0.0, 0.0, 0.0]), P)
    u = ekf.update(np.array([0.0, 0.0, -3.1]), H_POSE, np.diag([0.01, 0.01, 0.01]), angle_rows=(2,))
    gap = 2 * math.pi - 6.2  # the short way from 3.1 to -3.1
    assert u.accepted and u.y[2] == pytest.approx(gap, abs=1e-12)
    assert -math.pi <= ekf.x[2] < 0  # crossed +pi and is wrapped
    assert wrap_angle(ekf.x[2] - 3.1) == pytest.approx(0.75 * gap, abs=1e-12)


def test_pose_mode_follows_the_odometry_heading_across_pi():
    core = EstimatorCore(dataclasses.replace(EkfParams(), odom_mode="pose"), (0.0, 0.0, math.pi - 0.05))
    yaw = math.pi - 0.05
    for _ in range(120):  # turning at 1 rad/s through +pi
        yaw = wrap_angle(yaw + 1.0 * DT_S)
        states, _ = core.step(np.array([0.0, 0.0, yaw, 0.0, 1.0]), 1.0, None)
    assert abs(wrap_angle(states["ekf"][0][2] - yaw)) < 0.01
    assert core.health["odom"].rejected == 0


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


# ---- NEES ---------------------------------------------------------------------------------------
def test_average_band_is_the_chi2_quantiles_of_the_mean():
    lo, hi = average_band(100)
    assert lo == pytest.approx(chi2.ppf(0.025, 300) / 100) and hi == pytest.approx(chi2.ppf(0.975, 300) / 100)
    assert lo < 3 < hi


def test_nees_of_a_consistent_filter_lies_in_its_band_and_an_overconfident_one_does_not():
    rng = np.random.default_rng(5)
    n = 2000
    cov = np.tile(np.diag([0.01, 0.04, 0.001]), (n, 1, 1))
    err = rng.multivariate_normal(np.zeros(3), cov[0], n)
    gt = np.column_stack((rng.uniform(0, 5, n), rng.uniform(0, 5, n), rng.uniform(-3, 3, n)))
    est = gt + err
    est[:, 2] = wrap_angle(est[:, 2])
    s = nees_summary(gt, est, cov)
    assert s["nees_inside"] and s["nees_mean"] == pytest.approx(3.0, abs=0.3)
    assert s["nees_samples_effective"] == pytest.approx(n, rel=0.3)  # white errors: ~independent
    assert not nees_summary(gt, est, cov / 4)["nees_inside"]
    assert nees_series(gt[:1], est[:1], cov[:1])[0] == pytest.approx(
        float(err[0] @ np.linalg.inv(cov[0]) @ err[0]), rel=1e-9)


def test_a_random_walk_has_a_long_autocorrelation_time():
    rng = np.random.default_rng(6)
    walk = np.cumsum(rng.normal(size=5000))
    assert integrated_autocorrelation_time(walk) > 50
    assert integrated_autocorrelation_time(rng.normal(size=5000)) < 1.5
