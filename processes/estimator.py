"""estimator: the study's three state-estimation modes, side by side on the same inputs.

Subscribes: clock, odom (wheel odometry), imu, cmd_vel (the command of the previous tick).
Publishes at every tick: estimate/ekf, estimate/odom_only, estimate/dead_reckoning
(nav_msgs/Odometry with covariance, stamped t_k).
- dead reckoning integrates the commanded velocities only;
- odometry only passes the wheel odometry through;
- the EKF over [x, y, yaw, v, w] predicts with the unicycle model and its Jacobian, then updates
  sequentially from odometry and from the gyro (H = e_w), each with its own noise, angle residuals
  wrapped, Joseph-form covariance, Mahalanobis gating. Odometry is fused as what the wheels really
  measure, (v, w) (`ekf.odom_mode = "velocity"`, robot_localization's differential use), or as the
  study did, its whole drifting pose and twist (`"pose"`, H = I).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from common.clock import DT_S
from common.geometry import wrap_angle
from common.scenario import EkfParams

YAW = 2  # index of the angle in the state [x, y, yaw, v, w]
GATE_PROBABILITY = 0.9999  # an innovation less likely than this under the filter's own S is an outlier


# ---- core ---------------------------------------------------------------------------------------
def unicycle(x: np.ndarray, dt: float) -> np.ndarray:
    """f(x): x' = x + v dt cos(yaw), y' = y + v dt sin(yaw), yaw' = yaw + w dt, v' = v, w' = w."""
    px, py, yaw, v, w = x
    return np.array([px + v * dt * math.cos(yaw), py + v * dt * math.sin(yaw),
                     wrap_angle(yaw + w * dt), v, w])


def unicycle_jacobian(x: np.ndarray, dt: float) -> np.ndarray:
    """F = df/dx at x:
    d x'/d yaw = -v dt sin(yaw)   d x'/d v = dt cos(yaw)
    d y'/d yaw =  v dt cos(yaw)   d y'/d v = dt sin(yaw)
    d yaw'/d w = dt
    """
    _, _, yaw, v, _ = x
    F = np.eye(5)
    F[0, 2], F[0, 3] = -v * dt * math.sin(yaw), dt * math.cos(yaw)
    F[1, 2], F[1, 3] = v * dt * math.cos(yaw), dt * math.sin(yaw)
    F[2, 4] = dt
    return F


@dataclass
class Update:
    """What one measurement update did, kept for inspection (filterpy style)."""

    y: np.ndarray  # innovation
    S: np.ndarray  # innovation covariance
    mahalanobis2: float
    accepted: bool


class Ekf:
    """EKF over [x [m], y [m], yaw [rad], v [m/s], w [rad/s]]."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, Q_rate: np.ndarray):
        self.x = np.asarray(x0, dtype=float).copy()
        self.P = np.asarray(P0, dtype=float).copy()
        self.Q_rate = Q_rate  # continuous noise densities; Q = Q_rate * dt
        self.rejected = 0

    def predict(self, dt: float) -> None:
        F = unicycle_jacobian(self.x, dt)
        self.x = unicycle(self.x, dt)
        self.P = F @ self.P @ F.T + self.Q_rate * dt

    def update(self, z: np.ndarray, H: np.ndarray, R: np.ndarray, angle_rows=()) -> Update:
        """Sequential linear update; rows of z listed in angle_rows are wrapped residuals."""
        y = z - H @ self.x
        for row in angle_rows:
            y[row] = wrap_angle(y[row])
        S = H @ self.P @ H.T + R
        d2 = float(y @ np.linalg.solve(S, y))
        if d2 > chi2.ppf(GATE_PROBABILITY, df=len(z)):
            self.rejected += 1
            return Update(y, S, d2, False)
        K = np.linalg.solve(S, H @ self.P).T  # P H^T S^-1 (S and P symmetric)
        self.x = self.x + K @ y
        self.x[YAW] = wrap_angle(self.x[YAW])
        # Joseph form: stays symmetric positive definite even with a suboptimal gain or round-off.
        I_KH = np.eye(len(self.x)) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T
        self.P = (self.P + self.P.T) / 2
        return Update(y, S, d2, True)


H_ODOM_POSE = np.eye(5)
H_ODOM_VELOCITY = np.eye(5)[3:]
H_GYRO = np.array([[0.0, 0.0, 0.0, 0.0, 1.0]])


class EstimatorCore:
    """Dead reckoning, odometry only and the EKF; `step` takes one tick's inputs."""

    def __init__(self, params: EkfParams, start_pose: tuple[float, float, float]):
        self.params = params
        x0 = np.array([*start_pose, 0.0, 0.0])
        p = params
        self.ekf = Ekf(x0, np.eye(5) * p.init_sigma**2,
                       np.diag([p.q_xy_m2ps, p.q_xy_m2ps, p.q_yaw_rad2ps, p.q_v_m2ps3, p.q_w_rad2ps3]))
        self.R_odom = np.diag([p.odom_xy_sigma_m**2, p.odom_xy_sigma_m**2, p.odom_yaw_sigma_rad**2,
                               p.odom_v_sigma_mps**2, p.odom_w_sigma_radps**2])
        self.R_gyro = np.array([[p.gyro_sigma_radps**2]])
        self.dead_reckoning = x0.copy()
        self.odom_only = x0.copy()
        self.started = False

    def step(self, odom: np.ndarray, gyro_z: float, cmd_prev: tuple[float, float] | None) -> dict:
        """odom = (x, y, yaw, v, w) of the wheel odometry at this tick; cmd_prev = (v, w) commanded
        over the last tick (None at the first). Returns {mode: (state(5), covariance(5x5))}."""
        if cmd_prev is not None:
            v, w = cmd_prev
            self.dead_reckoning = unicycle(np.array([*self.dead_reckoning[:3], v, w]), DT_S)
        self.odom_only = np.asarray(odom, dtype=float).copy()
        if self.started:
            self.ekf.predict(DT_S)
        self.started = True
        if self.params.odom_mode == "pose":
            self.ekf.update(np.asarray(odom, dtype=float), H_ODOM_POSE, self.R_odom, angle_rows=(YAW,))
        else:
            self.ekf.update(np.asarray(odom[3:], dtype=float), H_ODOM_VELOCITY, self.R_odom[3:, 3:])
        self.ekf.update(np.array([gyro_z]), H_GYRO, self.R_gyro)
        zero = np.zeros((5, 5))
        return {"ekf": (self.ekf.x.copy(), self.ekf.P.copy()),
                "odom_only": (self.odom_only, self.R_odom),
                "dead_reckoning": (self.dead_reckoning.copy(), zero)}


def odometry_covariances(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map the 5x5 state covariance onto ROS's 6x6 pose (x, y, .., yaw) and twist (vx, .., wz)."""
    pose = np.zeros((6, 6))
    idx = [0, 1, 5]
    pose[np.ix_(idx, idx)] = P[:3, :3]
    twist = np.zeros((6, 6))
    twist[np.ix_([0, 5], [0, 5])] = P[3:, 3:]
    return pose.ravel(), twist.ravel()


# ---- shell --------------------------------------------------------------------------------------
class Shell:
    def __init__(self, ctx):
        self.ctx = ctx
        self.core = EstimatorCore(ctx.scenario.ekf, ctx.scenario.start_pose)

    def on_tick(self, tick: int, inputs: dict):
        from common import messages
        from common.clock import tick_to_ns
        from common.errors import MessageRejected

        ns = tick_to_ns(tick)
        try:
            odom = messages.odometry_state(inputs["odom"])
            gyro = messages.imu_gyro_z(inputs["imu"])
            cmd = messages.twist_vw(inputs["cmd_vel"]) if inputs.get("cmd_vel") is not None else None
        except MessageRejected as exc:
            self.ctx.drops.drop("inputs", str(exc))
            return []
        out = []
        states = self.core.step(odom, gyro, cmd)
        for mode, (x, P) in states.items():
            pose_cov, twist_cov = odometry_covariances(P)
            out.append((f"estimate/{mode}", messages.odometry(ns, *x, pose_cov=pose_cov,
                                                              twist_cov=twist_cov)))
        self._log(states)
        return out

    def _log(self, states: dict) -> None:
        pts = [[x[0], x[1], 0.05] for x, _ in states.values()]
        self.ctx.rerun.points("world/estimates", pts, radii=0.05, labels=list(states),
                              colors=[[40, 200, 40], [40, 120, 255], [200, 40, 200]])


def main(argv=None) -> int:
    from common.node import run_process

    return run_process("estimator", __doc__, Shell, argv)


if __name__ == "__main__":
    raise SystemExit(main())
