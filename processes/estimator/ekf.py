"""The EKF over [x, y, yaw, v, w, b_g] (b_g: the gyro's bias): the unicycle motion model with its
Jacobian, the measurement models, and the textbook filter with gating.

The filter itself (`Ekf`) is `x, P` with `predict(f, F, Q)` and `update(z, H, R)`: wrapped angle
residuals, Joseph-form covariance, Mahalanobis gating, and Schmidt's consider update for states a
measurement must not move. What is fused when is the estimator core's business (core.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaincinv

from zenav.common.geometry import wrap_angle

X, Y, YAW, V, W, BIAS = range(6)  # the state [x [m], y [m], yaw [rad], v [m/s], w [rad/s], b_g [rad/s]]
N_STATE = 6
POSE = (X, Y, YAW)


def unicycle(x: np.ndarray, dt: float) -> np.ndarray:
    """Move the pose of x by its rates over dt [s], midpoint rule (the heading half-way through the
    step, exact for a constant-curvature arc to second order):
    x' = x + v dt cos(m), y' = y + v dt sin(m), yaw' = yaw + w dt, with m = yaw + w dt / 2;
    v, w and b_g are unchanged."""
    out = np.array(x, dtype=float)
    m = x[YAW] + x[W] * dt / 2
    out[X] += x[V] * dt * math.cos(m)
    out[Y] += x[V] * dt * math.sin(m)
    out[YAW] = wrap_angle(x[YAW] + x[W] * dt)
    return out


def unicycle_jacobian(x: np.ndarray, dt: float) -> np.ndarray:
    """F = d unicycle / d x at x (m = yaw + w dt / 2):
    d x'/d yaw = -v dt sin(m)   d x'/d v = dt cos(m)   d x'/d w = -v dt sin(m) dt/2
    d y'/d yaw =  v dt cos(m)   d y'/d v = dt sin(m)   d y'/d w =  v dt cos(m) dt/2
    d yaw'/d w = dt
    """
    m = x[YAW] + x[W] * dt / 2
    v = x[V]
    F = np.eye(len(x))
    F[X, YAW], F[X, V], F[X, W] = -v * dt * math.sin(m), dt * math.cos(m), -v * dt * math.sin(m) * dt / 2
    F[Y, YAW], F[Y, V], F[Y, W] = v * dt * math.cos(m), dt * math.sin(m), v * dt * math.cos(m) * dt / 2
    F[YAW, W] = dt
    return F


H_POSE = np.eye(N_STATE)[[X, Y, YAW]]  # odometry's pose (pose mode)
H_ODOM_RATES = np.eye(N_STATE)[[V, W]]  # odometry's (v, w)
H_GYRO = np.array([[0.0, 0.0, 0.0, 0.0, 1.0, 1.0]])  # the gyro measures w + b_g


@dataclass
class Update:
    """What one measurement update did, kept for inspection (filterpy style)."""

    y: np.ndarray  # innovation
    S: np.ndarray  # innovation covariance
    mahalanobis2: float
    accepted: bool


class Ekf:
    """x, P with `predict(f, F, Q)` and `update(z, H, R)`: the textbook EKF, nothing model-specific
    beyond wrapping the yaw of the state."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, gate_probability: float = 0.9999):
        self.x = np.asarray(x0, dtype=float).copy()
        self.P = np.asarray(P0, dtype=float).copy()
        self.gate_probability = gate_probability
        self._gate: dict[int, float] = {}  # chi2 quantile by dof, computed once per dof
        self.last: Update | None = None

    def gate(self, dof: int) -> float:
        """The squared Mahalanobis distance beyond which a measurement of `dof` rows is an outlier."""
        if dof not in self._gate:
            # chi2(dof).ppf(p), as scipy.stats computes it, without loading scipy.stats itself
            self._gate[dof] = float(2 * gammaincinv(dof / 2, self.gate_probability))
        return self._gate[dof]

    def predict(self, f, F: np.ndarray, Q: np.ndarray) -> None:
        """x = f(x); P = F P F^T + Q (F evaluated at the prior, as the caller computed it)."""
        self.x = f(self.x)
        self.P = F @ self.P @ F.T + Q
        self.P = (self.P + self.P.T) / 2

    def update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray, angle_rows=(), consider=()) -> Update:
        """Linear update; rows of z listed in angle_rows are wrapped residuals. Gated: an innovation
        whose squared Mahalanobis distance exceeds chi2(len(z)).ppf(gate_probability) is not fused.
        States listed in `consider` are not moved by this measurement (Schmidt's consider update:
        their gain rows are zero); the Joseph form keeps P the true covariance of that gain."""
        y = np.asarray(z, dtype=float) - H @ self.x
        for row in angle_rows:
            y[row] = wrap_angle(y[row])
        S = H @ self.P @ H.T + R
        d2 = float(y @ np.linalg.solve(S, y))
        if not d2 <= self.gate(len(y)):  # NaN fails too
            self.last = Update(y, S, d2, False)
            return self.last
        K = np.linalg.solve(S, H @ self.P).T  # P H^T S^-1 (S and P symmetric)
        if len(consider):
            K[list(consider)] = 0.0
        self.x = self.x + K @ y
        self.x[YAW] = wrap_angle(self.x[YAW])
        # Joseph form: stays symmetric positive definite even with a suboptimal gain or round-off.
        I_KH = np.eye(len(self.x)) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T
        self.P = (self.P + self.P.T) / 2
        self.last = Update(y, S, d2, True)
        return self.last
