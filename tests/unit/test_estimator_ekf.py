"""processes/estimator/ekf.py: the motion model and its Jacobian, the filter's predict and update
against hand-worked maths, the Joseph form, gating, angle wrapping."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from zenav.common.geometry import wrap_angle
from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.params import EkfParams
from zenav.processes.estimator.ekf import (
    H_GYRO,
    H_ODOM_RATES,
    H_POSE,
    N_STATE,
    YAW,
    Ekf,
    unicycle,
    unicycle_jacobian,
)


def random_spd(rng, n: int, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T + n * np.eye(n))


def random_state(rng) -> np.ndarray:
    return np.array([*rng.uniform(-5, 5, 2), rng.uniform(-3, 3), rng.uniform(-2, 2),
                     rng.uniform(-3, 3), rng.uniform(-0.01, 0.01)])


def finite_difference_jacobian(x: np.ndarray, dt: float, eps: float = 1e-6) -> np.ndarray:
    numeric = np.empty((N_STATE, N_STATE))
    for j in range(N_STATE):
        e = np.zeros(N_STATE)
        e[j] = eps
        diff = unicycle(x + e, dt) - unicycle(x - e, dt)
        diff[YAW] = wrap_angle(diff[YAW])
        numeric[:, j] = diff / (2 * eps)
    return numeric


def test_unicycle_jacobian_matches_a_central_finite_difference_at_the_tick():
    rng = np.random.default_rng(0)
    for _ in range(100):
        x = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-3, 3),
                      rng.uniform(-0.1, 0.1)])
        F = unicycle_jacobian(x, DT_S)
        assert np.allclose(F, finite_difference_jacobian(x, DT_S), atol=1e-8, rtol=0)


def test_unicycle_jacobian_matches_a_central_finite_difference_over_random_steps():
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = random_state(rng)
        dt = rng.uniform(0.001, 0.1)
        F = unicycle_jacobian(x, dt)
        assert F.shape == (N_STATE, N_STATE)
        assert np.allclose(F, finite_difference_jacobian(x, dt), atol=1e-8, rtol=0)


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


def test_joseph_update_keeps_P_symmetric_positive_definite_over_2000_random_updates():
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


def test_the_gate_is_scipys_chi2_quantile_to_the_last_bit():
    for p in (0.9999, 0.99, 0.5):
        ekf = Ekf(np.zeros(N_STATE), np.eye(N_STATE), gate_probability=p)
        for dof in range(1, 7):
            assert ekf.gate(dof) == float(chi2.ppf(p, df=dof))


def test_joseph_update_keeps_P_symmetric_positive_definite_over_10000_random_steps():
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


def test_angle_residual_is_wrapped_across_pi_and_the_estimate_crosses_it():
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
