"""The study's three state estimates, side by side on the same inputs, one tick at a time:
- dead reckoning integrates the commanded velocities only;
- odometry only passes the wheel odometry through;
- the EKF (ekf.py) updates the rates sequentially from odometry (v, w) and from the gyro (w + b_g),
  each with its own noise, then moves the pose with them (unicycle, midpoint rule, and its
  Jacobian); the rate updates leave the pose alone (Schmidt consider update, covariance kept exact
  by the Joseph form). Angle residuals wrapped, Mahalanobis gating (rejections counted per sensor).
  An input that is missing, NaN or gated out is not fused: the filter predicts only, and one
  missing for `ekf.silent_after_s` is flagged silent. `ekf.odom_mode = "velocity"` fuses what the
  wheels really measure, (v, w) (robot_localization's differential use); `"pose"` also fuses
  odometry's drifting pose, as the study did (H = I on x, y, yaw, v, w).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from zenav.common.geometry import compose, invert
from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.params import EkfParams
from zenav.processes.estimator.ekf import (
    BIAS,
    H_GYRO,
    H_ODOM_RATES,
    H_POSE,
    N_STATE,
    POSE,
    Ekf,
    V,
    W,
    unicycle,
    unicycle_jacobian,
)

SENSORS = ("odom", "gyro")


@dataclass
class SensorHealth:
    """Per sensor: ticks missing (absent, NaN), rejected by the gate, and whether it is silent now."""

    missing: int = 0
    rejected: int = 0
    silent_episodes: int = 0
    run: int = 0  # consecutive ticks without a fused measurement
    silent: bool = False


@dataclass
class StepReport:
    """What a step did beyond the estimates: sensors gated out, went silent, came back; resets."""

    rejected: list[str] = field(default_factory=list)
    went_silent: list[str] = field(default_factory=list)
    recovered: list[str] = field(default_factory=list)
    reset: str | None = None


class EstimatorCore:
    """Dead reckoning, odometry only and the EKF; `step` takes one tick's inputs."""

    def __init__(self, params: EkfParams, start_pose: tuple[float, float, float]):
        self.params = p = params
        self.start = np.array([*start_pose, 0.0, 0.0, 0.0])
        self.P0 = np.diag([p.init_xy_sigma_m**2, p.init_xy_sigma_m**2, p.init_yaw_sigma_rad**2,
                           p.init_v_sigma_mps**2, p.init_w_sigma_radps**2, p.init_bias_sigma_radps**2])
        self.ekf = Ekf(self.start, self.P0, p.gate_probability)
        # continuous white-noise densities; the discrete Q of a step is Q_rate * dt
        self.Q_rates = np.diag([0, 0, 0, p.q_v_m2ps3, p.q_w_rad2ps3, p.q_bias_rad2ps3])
        self.Q_pose = np.diag([p.q_xy_m2ps, p.q_xy_m2ps, p.q_yaw_rad2ps, 0, 0, 0])
        self.R_pose = np.diag([p.odom_xy_sigma_m**2, p.odom_xy_sigma_m**2, p.odom_yaw_sigma_rad**2])
        self.R_gyro = np.array([[p.gyro_sigma_radps**2]])
        self.silent_after = max(1, round(p.silent_after_s / DT_S))
        self.health = {s: SensorHealth() for s in SENSORS}
        self.resets = 0
        self.dead_reckoning = self.start[:5].copy()
        self.odom_only = self.start[:5].copy()
        self.started = False

    def _Q_pose(self, v: float) -> np.ndarray:
        """Pose noise of a step: a floor per second plus a part per metre driven (slip and wheel
        radius errors grow with distance, not with time)."""
        q_xy = self.params.q_xy_per_m_m2pm * abs(v) * DT_S
        return self.Q_pose * DT_S + np.diag([q_xy, q_xy, 0, 0, 0, 0])

    def R_odom_rates(self, v_measured: float, w_measured: float) -> np.ndarray:
        """Odometry's (v, w) noise. Its yaw rate errs in proportion to the yaw rate (scrub and slip
        while turning) and to the speed (unequal wheel radii), and is exact at rest, where it pins
        the gyro bias: sigma_w^2 = sigma_w0^2 + (k_w w)^2 + (k_v v)^2."""
        p = self.params
        if v_measured == 0.0 and w_measured == 0.0 and p.odom_w_sigma_at_rest_radps > 0:
            # both encoders still: the chassis is not turning (zero-velocity update); the gyro
            # then reads its bias alone
            return np.diag([p.odom_v_sigma_mps**2, p.odom_w_sigma_at_rest_radps**2])
        sw2 = (p.odom_w_sigma_radps**2 + (p.odom_w_sigma_per_radps * w_measured) ** 2
               + (p.odom_w_sigma_per_mps * v_measured) ** 2)
        return np.diag([p.odom_v_sigma_mps**2, sw2])

    def step(self, odom: np.ndarray | None, gyro_z: float | None,
             cmd_prev: tuple[float, float] | None) -> tuple[dict, StepReport]:
        """One tick. odom = (x, y, yaw, v, w) of the wheel odometry at this tick (its v, w: over the
        last tick), gyro_z [rad/s]; None for an input that is missing or unusable: the filter then
        predicts without it. cmd_prev = (v, w) commanded over the last tick (None at the first).
        Returns ({mode: (state (5,) x, y, yaw, v, w; covariance (5, 5))}, StepReport)."""
        report = StepReport()
        odom = None if odom is None or not np.all(np.isfinite(odom)) else np.asarray(odom, dtype=float)
        gyro_z = None if gyro_z is None or not math.isfinite(gyro_z) else float(gyro_z)
        if cmd_prev is not None:
            v, w = cmd_prev
            self.dead_reckoning = unicycle(np.array([*self.dead_reckoning[:3], v, w]), DT_S)
        if odom is not None:
            self.odom_only = odom.copy()
        if self.started:
            fused = self._filter(odom, gyro_z, report)
        else:
            fused = {s: odom is not None if s == "odom" else gyro_z is not None for s in SENSORS}
        self.started = True
        self._track_health(fused, odom is None, gyro_z is None, report)
        if not (np.all(np.isfinite(self.ekf.x)) and np.all(np.isfinite(self.ekf.P))):
            report.reset = "state or covariance not finite"
            self._reset(odom)
        zero = np.zeros((5, 5))
        return ({"ekf": (self.ekf.x[:5].copy(), self.ekf.P[:5, :5].copy()),
                 "odom_only": (self.odom_only.copy(), zero),
                 "dead_reckoning": (self.dead_reckoning.copy(), zero)}, report)

    def _filter(self, odom: np.ndarray | None, gyro_z: float | None, report: StepReport) -> dict:
        """The EKF's tick after the first: rates predicted and updated, then the pose moved with
        them (and, in pose mode, odometry's pose fused). Returns {sensor: fused this tick}."""
        fused = {"odom": False, "gyro": False}
        # rates first: odometry's and the gyro's rates are over (t_k-1, t_k], the interval the
        # pose is then moved over; moving the pose with the previous tick's rates would lag a tick.
        self.ekf.predict(lambda x: x, np.eye(N_STATE), self.Q_rates * DT_S)
        # The rates say how the robot moves now, not where it is: they do not move the pose
        # (consider states). Through the pose's correlation with the gyro bias, a turn's worth
        # of scrubbing odometry (an error that persists, fused as if white) would otherwise
        # shift the position by tens of cm in a second.
        if odom is not None:
            fused["odom"] = self._fuse("odom", odom[[V, W]], H_ODOM_RATES, self.R_odom_rates(odom[V], odom[W]),
                                       report, consider=POSE)
        if gyro_z is not None:
            fused["gyro"] = self._fuse("gyro", np.array([gyro_z]), H_GYRO, self.R_gyro, report,
                                       consider=POSE)
        F = unicycle_jacobian(self.ekf.x, DT_S)
        self.ekf.predict(lambda x: unicycle(x, DT_S), F, self._Q_pose(self.ekf.x[V]))
        if self.params.odom_mode == "pose" and odom is not None and fused["odom"]:
            self._fuse("odom", odom[:3], H_POSE, self.R_pose, report, angle_rows=(2,))
        return fused

    def _fuse(self, sensor: str, z, H, R, report: StepReport, angle_rows=(), consider=()) -> bool:
        u = self.ekf.update(z, H, R, angle_rows, consider)
        if not u.accepted:
            self.health[sensor].rejected += 1
            report.rejected.append(sensor)
        return u.accepted

    def _track_health(self, fused: dict, odom_missing: bool, gyro_missing: bool, report: StepReport):
        for sensor, missing in (("odom", odom_missing), ("gyro", gyro_missing)):
            h = self.health[sensor]
            h.missing += int(missing)
            h.run = 0 if fused[sensor] else h.run + 1
            if h.run >= self.silent_after and not h.silent:
                h.silent, h.silent_episodes = True, h.silent_episodes + 1
                report.went_silent.append(sensor)
            elif h.run == 0 and h.silent:
                h.silent = False
                report.recovered.append(sensor)

    def _reset(self, odom: np.ndarray | None) -> None:
        """A diverged filter restarts from the odometry's pose (else its last start) with P0."""
        self.resets += 1
        x0 = self.start.copy()
        if odom is not None:
            x0[:5] = odom
        self.ekf = Ekf(x0, self.P0, self.params.gate_probability)

    def bias_radps(self) -> float:
        """The EKF's gyro bias estimate [rad/s]."""
        return float(self.ekf.x[BIAS])

    def stats(self) -> dict:
        """Resets, the bias estimate, and per sensor the ticks missing, rejected, and silent episodes."""
        return {"resets": self.resets, "bias_radps": self.bias_radps(),
                **{f"{s}_{k}": getattr(h, k) for s, h in self.health.items()
                   for k in ("missing", "rejected", "silent_episodes")}}


def checkpoint(core: EstimatorCore, odom: np.ndarray) -> dict:
    """What a restarted estimator resumes from: the EKF's state (bias included) and dead reckoning,
    with the odometry's pose at the same tick (plain floats, for JSON)."""
    return {"ekf": [float(v) for v in core.ekf.x], "dead_reckoning": [float(v) for v in core.dead_reckoning],
            "odom": [float(v) for v in odom[:3]]}


def resumed(params: EkfParams, saved: dict, odom: np.ndarray) -> EstimatorCore:
    """An estimator restarted mid-run, resumed from `saved` (a checkpoint of an earlier tick): its
    EKF and dead-reckoning poses moved by what the odometry measured since, odom_then^-1 * odom_now,
    so each estimate stays in the frame it was in (the map correction others hold stays valid); the
    EKF keeps its rates and gyro bias, with the start's covariance."""
    moved = compose(invert(tuple(saved["odom"])), tuple(odom[:3]))
    core = EstimatorCore(params, compose(tuple(saved["ekf"][:3]), moved))
    core.ekf.x[3:] = saved["ekf"][3:]
    core.dead_reckoning[:3] = compose(tuple(saved["dead_reckoning"][:3]), moved)
    core.dead_reckoning[3:] = saved["dead_reckoning"][3:]
    core.odom_only = np.asarray(odom, dtype=float).copy()
    return core


def odometry_covariances(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map the 5x5 (x, y, yaw, v, w) covariance onto ROS's 6x6 pose (x, y, .., yaw) and twist
    (vx, .., wz), each flattened row-major (36,)."""
    pose = np.zeros((6, 6))
    idx = [0, 1, 5]
    pose[np.ix_(idx, idx)] = P[:3, :3]
    twist = np.zeros((6, 6))
    twist[np.ix_([0, 5], [0, 5])] = P[3:5, 3:5]
    return pose.ravel(), twist.ravel()
