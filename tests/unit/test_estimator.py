"""processes/estimator/shell.py: motion model, EKF update against hand-worked maths, gating, wrapping."""

import functools
import math

import numpy as np
import pytest
from scipy.stats import chi2

from zenav.common.protocol.clock import DT_S
from zenav.common.geometry import wrap_angle
from zenav.common.scenario.params import EkfParams
from zenav.processes.estimator import shell as estimator
from zenav.processes.estimator.shell import (
    H_GYRO,
    H_ODOM_RATES,
    H_POSE,
    N_STATE,
    YAW,
    Ekf,
    EstimatorCore,
    odometry_covariances,
    unicycle,
    unicycle_jacobian,
)


class _CachedChi2:
    """scipy's chi2 with ppf cached: the gate depends on (probability, df) only, and an uncached
    ppf dominates 10,000 updates."""

    @functools.cache
    def ppf(self, q, df):
        return chi2.ppf(q, df=df)


def random_spd(rng, n: int, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T + n * np.eye(n))


def random_state(rng) -> np.ndarray:
    return np.array([*rng.uniform(-5, 5, 2), rng.uniform(-3, 3), rng.uniform(-2, 2),
                     rng.uniform(-3, 3), rng.uniform(-0.01, 0.01)])


def test_unicycle_jacobian_matches_a_central_finite_difference():
    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(200):
        x = random_state(rng)
        dt = rng.uniform(0.001, 0.1)
        F = unicycle_jacobian(x, dt)
        assert F.shape == (N_STATE, N_STATE)
        numeric = np.empty((N_STATE, N_STATE))
        for j in range(N_STATE):
            e = np.zeros(N_STATE)
            e[j] = eps
            diff = unicycle(x + e, dt) - unicycle(x - e, dt)
            diff[YAW] = wrap_angle(diff[YAW])
            numeric[:, j] = diff / (2 * eps)
        assert np.allclose(F, numeric, atol=1e-8, rtol=0)


def test_unicycle_moves_along_the_mid_step_heading_and_wraps_yaw():
    x = unicycle(np.array([1.0, 2.0, math.pi - 0.01, 2.0, 1.2, 0.003]), 0.1)
    mid = math.pi - 0.01 + 0.06
    assert x[0] == pytest.approx(1.0 + 0.2 * math.cos(mid), abs=1e-15)
    assert x[1] == pytest.approx(2.0 + 0.2 * math.sin(mid), abs=1e-15)
    assert x[2] == pytest.approx(-math.pi + 0.11, abs=1e-12)
    assert (x[3], x[4], x[5]) == (2.0, 1.2, 0.003)


def hand_update(x, P, z, H, R):
    """The textbook step, written out separately: K = P H^T (H P H^T + R)^-1, Joseph covariance."""
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    y = z - H @ x
    x_new = x + K @ y
    I_KH = np.eye(len(x)) - K @ H
    P_joseph = I_KH @ P @ I_KH.T + K @ R @ K.T
    P_simple = (np.eye(len(x)) - K @ H) @ P
    return x_new, P_joseph, P_simple, y, S


@pytest.mark.parametrize("H", [H_POSE, H_ODOM_RATES, H_GYRO], ids=["pose", "rates", "gyro"])
def test_one_update_matches_a_hand_worked_step(H):
    rng = np.random.default_rng(1)
    x = np.array([1.0, -2.0, 0.4, 0.7, -0.2, 0.001])
    P = random_spd(rng, N_STATE, 0.01)
    R = random_spd(rng, len(H), 0.01)
    z = H @ x + rng.multivariate_normal(np.zeros(len(H)), R)
    ekf = Ekf(x, P)
    result = ekf.update(z, H, R)
    x_hand, P_joseph, P_simple, y, S = hand_update(x, P, z, H, R)
    assert result.accepted and ekf.last is result
    assert np.allclose(result.y, y, atol=1e-12, rtol=0)
    assert np.allclose(result.S, S, atol=1e-12, rtol=0)
    assert result.mahalanobis2 == pytest.approx(float(y @ np.linalg.inv(S) @ y), abs=1e-12)
    assert np.allclose(ekf.x, x_hand, atol=1e-12, rtol=0)
    assert np.allclose(ekf.P, P_joseph, atol=1e-12, rtol=0)
    assert np.allclose(ekf.P, P_simple, atol=1e-12, rtol=0)  # optimal gain: both forms agree


def test_predict_applies_f_and_F_P_F_transpose_plus_Q():
    rng = np.random.default_rng(2)
    x = np.array([0.5, 0.5, 1.0, 0.8, 0.3, 0.0])
    P = random_spd(rng, N_STATE, 0.01)
    Q = np.diag([1e-4, 1e-4, 1e-4, 1.0, 1.0, 1e-8]) * DT_S
    F = unicycle_jacobian(x, DT_S)
    ekf = Ekf(x, P)
    ekf.predict(lambda s: unicycle(s, DT_S), F, Q)
    assert np.array_equal(ekf.x, unicycle(x, DT_S))
    assert np.allclose(ekf.P, F @ P @ F.T + Q, atol=1e-15, rtol=0)
    assert np.array_equal(ekf.P, ekf.P.T)


def test_joseph_update_keeps_P_symmetric_positive_definite_over_10000_random_steps(monkeypatch):
    monkeypatch.setattr(estimator, "chi2", _CachedChi2())
    rng = np.random.default_rng(3)
    p = EkfParams()
    Q = np.diag([p.q_xy_m2ps, p.q_xy_m2ps, p.q_yaw_rad2ps, p.q_v_m2ps3, p.q_w_rad2ps3,
                 p.q_bias_rad2ps3]) * DT_S
    ekf = Ekf(np.array([0.0, 0.0, 0.0, 0.5, 0.1, 0.0]), np.eye(N_STATE) * 1e-4)
    truth = ekf.x.copy()
    models = [(H_POSE, (2,)), (H_ODOM_RATES, ()), (H_GYRO, ())]
    accepted = 0
    for _ in range(10_000):
        truth[3:5] = np.clip(truth[3:5] + rng.normal(0, 0.05, 2), -2, 2)
        truth = unicycle(truth, DT_S)
        ekf.predict(lambda s: unicycle(s, DT_S), unicycle_jacobian(ekf.x, DT_S), Q)
        H, angle_rows = models[rng.integers(3)]
        sigma = 10.0 ** rng.uniform(-6, 0, len(H))  # from nearly exact to very noisy sensors
        z = H @ truth + rng.normal(0, sigma)
        if angle_rows:
            z[2] = wrap_angle(z[2])
        accepted += ekf.update(z, H, np.diag(sigma**2), angle_rows=angle_rows).accepted
        assert np.array_equal(ekf.P, ekf.P.T)
        np.linalg.cholesky(ekf.P)  # raises unless positive definite
        assert np.all(np.isfinite(ekf.x))
    assert accepted > 9000
    assert np.linalg.eigvalsh(ekf.P).min() > 0


def test_gating_rejects_a_5_sigma_odometry_jump_and_leaves_the_filter_untouched():
    P = np.diag([1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-6])
    R = np.diag([0.05**2, 0.05**2])
    x = np.array([1.0, 2.0, 0.3, 0.5, 0.0, 0.0])
    ekf = Ekf(x, P, gate_probability=0.9999)
    sigma_v = math.sqrt(P[3, 3] + R[0, 0])
    result = ekf.update(np.array([0.5 + 5 * sigma_v, 0.0]), H_ODOM_RATES, R)
    assert not result.accepted
    assert result.mahalanobis2 == pytest.approx(25.0, rel=1e-12)
    assert result.mahalanobis2 > chi2.ppf(0.9999, df=2)
    assert np.array_equal(ekf.x, x) and np.array_equal(ekf.P, P)
    ok = ekf.update(np.array([0.5 + 2 * sigma_v, 0.0]), H_ODOM_RATES, R)
    assert ok.accepted and ekf.x[3] > 0.5


def test_gating_rejects_a_nan_innovation():
    ekf = Ekf(np.zeros(N_STATE), np.eye(N_STATE))
    assert not ekf.update(np.array([math.nan]), H_GYRO, np.eye(1)).accepted
    assert np.all(np.isfinite(ekf.x))


def settled_core(params=None, ticks: int = 30) -> EstimatorCore:
    core = EstimatorCore(params or EkfParams(), (0.0, 0.0, 0.0))
    for _ in range(ticks):
        core.step(np.zeros(5), 0.0, (0.0, 0.0))
    return core


def test_estimator_core_gates_a_5_sigma_odometry_jump_and_counts_it():
    p = EkfParams()
    core = settled_core(p)
    # the innovation sigma of odometry's v at the next tick: P_vv grown by one tick, plus R_v
    sigma = math.sqrt(core.ekf.P[3, 3] + p.q_v_m2ps3 * DT_S + p.odom_v_sigma_mps**2)
    _, report = core.step(np.array([0.0, 0.0, 0.0, 5 * sigma, 0.0]), 0.0, (0.0, 0.0))
    assert report.rejected == ["odom"]
    assert core.health["odom"].rejected == 1 and core.health["gyro"].rejected == 0
    assert abs(core.ekf.x[3]) < 1e-9  # the jump did not move the estimate
    assert core.stats()["odom_rejected"] == 1
    _, report = core.step(np.array([0.0, 0.0, 0.0, 2 * sigma, 0.0]), 0.0, (0.0, 0.0))
    assert report.rejected == [] and core.health["odom"].rejected == 1
    assert core.ekf.x[3] > 0.1 * sigma


def test_angle_residual_is_wrapped_across_pi():
    P = np.diag([0.01, 0.01, 0.03, 0.01, 0.01, 1e-6])
    R = np.diag([0.01] * 3)
    x = np.array([0.0, 0.0, 3.1, 0.0, 0.0, 0.0])
    ekf = Ekf(x, P)
    result = ekf.update(np.array([0.0, 0.0, -3.1]), H_POSE, R, angle_rows=(2,))
    assert result.accepted
    gap = 2 * math.pi - 6.2  # the short way from 3.1 to -3.1
    assert result.y[2] == pytest.approx(gap, abs=1e-12)
    # the estimate crosses +pi toward the measurement by K gap = 0.75 gap, and is wrapped
    assert -math.pi <= ekf.x[2] < 0
    assert wrap_angle(ekf.x[2] - 3.1) == pytest.approx(0.75 * gap, abs=1e-12)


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


def test_odometry_covariances_place_x_y_yaw_and_v_w_in_ros_order():
    P = np.arange(25.0).reshape(5, 5)
    pose, twist = odometry_covariances(P)
    pose, twist = pose.reshape(6, 6), twist.reshape(6, 6)
    assert pose[0, 0] == P[0, 0] and pose[0, 5] == P[0, 2] and pose[5, 5] == P[2, 2]
    assert pose[1, 5] == P[1, 2] and pose[2, 2] == 0
    assert twist[0, 0] == P[3, 3] and twist[0, 5] == P[3, 4] and twist[5, 5] == P[4, 4]
    assert twist[1, 1] == 0
