"""estimator: the study's three state-estimation modes, side by side on the same inputs.

Subscribes: clock, odom (wheel odometry), imu, cmd_vel (the command of the previous tick).
Publishes at every tick: estimate/ekf, estimate/odom_only, estimate/dead_reckoning
(nav_msgs/Odometry with covariance, stamped t_k).
- dead reckoning integrates the commanded velocities only;
- odometry only passes the wheel odometry through;
- the EKF over [x, y, yaw, v, w, b_g] (b_g: the gyro's bias) updates the rates sequentially from
  odometry (v, w) and from the gyro (w + b_g), each with its own noise, then moves the pose with them
  (unicycle, midpoint rule, and its Jacobian); the rate updates leave the pose alone (Schmidt
  consider update, covariance kept exact by the Joseph form). Angle residuals wrapped, Joseph-form covariance,
  Mahalanobis gating (rejections counted per sensor and logged). An input that is missing, NaN or
  gated out is not fused: the filter predicts only, and one missing for `ekf.silent_after_s` is
  flagged silent (logged, counted, and in estimator.stats.json). `ekf.odom_mode = "velocity"` fuses
  what the wheels really measure, (v, w) (robot_localization's differential use); `"pose"` also
  fuses odometry's drifting pose, as the study did (H = I on x, y, yaw, v, w).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from zenav.common.protocol.clock import DT_S
from zenav.common.geometry import wrap_angle
from zenav.common.scenario.params import EkfParams
from zenav.common.protocol.topics import LIVE_EVERY_TICKS

X, Y, YAW, V, W, BIAS = range(6)  # the state [x [m], y [m], yaw [rad], v [m/s], w [rad/s], b_g [rad/s]]
N_STATE = 6
POSE = (X, Y, YAW)
SENSORS = ("odom", "gyro")


# ---- core ---------------------------------------------------------------------------------------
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


@dataclass
class Update:
    """What one measurement update did, kept for inspection (filterpy style)."""

    y: np.ndarray  # innovation
    S: np.ndarray  # innovation covariance
    mahalanobis2: float
    accepted: bool


class Ekf:
    """x, P with `predict(f, F, Q)` and `update(z, H, R)`: the textbook EKF, nothing model-specific."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, gate_probability: float = 0.9999):
        self.x = np.asarray(x0, dtype=float).copy()
        self.P = np.asarray(P0, dtype=float).copy()
        self.gate_probability = gate_probability
        self._gate: dict[int, float] = {}  # chi2 quantile by dof; scipy's ppf costs ~100 us a call
        self.last: Update | None = None

    def gate(self, dof: int) -> float:
        if dof not in self._gate:
            self._gate[dof] = float(chi2.ppf(self.gate_probability, df=dof))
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


H_POSE = np.eye(N_STATE)[[X, Y, YAW]]
H_ODOM_RATES = np.eye(N_STATE)[[V, W]]
H_GYRO = np.array([[0.0, 0.0, 0.0, 0.0, 1.0, 1.0]])  # the gyro measures w + b_g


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
        fused = {"odom": False, "gyro": False}
        if self.started:
            # rates first: odometry's and the gyro's rates are over (t_k-1, t_k], the interval the
            # pose is then moved over; moving the pose with the previous tick's rates would lag a tick.
            self.ekf.predict(lambda x: x, np.eye(N_STATE), self.Q_rates * DT_S)
            # The rates say how the robot moves now, not where it is: they do not move the pose
            # (consider states). Through the pose's correlation with the gyro bias, a turn's worth
            # of scrubbing odometry (an error that persists, fused as if white) would otherwise
            # shift the position by tens of cm in a second (seen on `long`: 0.5 m standing still).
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

    def stats(self) -> dict:
        return {"resets": self.resets, "bias_radps": float(self.ekf.x[BIAS]),
                **{f"{s}_{k}": getattr(h, k) for s, h in self.health.items()
                   for k in ("missing", "rejected", "silent_episodes")}}


def odometry_covariances(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map the 5x5 (x, y, yaw, v, w) covariance onto ROS's 6x6 pose (x, y, .., yaw) and twist
    (vx, .., wz)."""
    pose = np.zeros((6, 6))
    idx = [0, 1, 5]
    pose[np.ix_(idx, idx)] = P[:3, :3]
    twist = np.zeros((6, 6))
    twist[np.ix_([0, 5], [0, 5])] = P[3:5, 3:5]
    return pose.ravel(), twist.ravel()


# ---- shell --------------------------------------------------------------------------------------
class Shell:
    def __init__(self, ctx):
        self.ctx = ctx
        self.core = EstimatorCore(ctx.scenario.ekf, ctx.scenario.start_pose)
        self.last_tick = {"odom": -1, "imu": -1}
        self.fresh = True
        self.handled = -1  # the last tick stepped

    def _input(self, inputs: dict, name: str, tick: int, convert):
        """A message of this tick converted, or None (absent, repeated, unusable: counted, logged)."""
        from zenav.common.protocol import messages
        from zenav.common.protocol.clock import ns_to_tick
        from zenav.common.errors import MessageRejected

        msg = inputs.get(name)
        if msg is None:
            return None
        try:
            stamp = ns_to_tick(messages.stamp_ns(msg))
            value = convert(msg)
        except (MessageRejected, AttributeError) as exc:
            self.ctx.drops.drop(name, str(exc))
            return None
        if stamp <= self.last_tick.get(name, -1):  # realtime: nothing new since the last tick
            return None
        self.last_tick[name] = stamp
        return value

    def on_tick(self, tick: int, inputs: dict):
        from zenav.common.protocol import messages
        from zenav.common.protocol.clock import tick_to_ns

        ns = tick_to_ns(tick)
        odom = self._input(inputs, "odom", tick, messages.odometry_state)
        gyro = self._input(inputs, "imu", tick, messages.imu_gyro_z)
        cmd = self._input(inputs, "cmd_vel", tick, messages.twist_vw)
        if self.fresh and tick > 0 and odom is not None:
            # restarted mid-run: the start pose is stale; the latest odometry is the best we have
            self.core = EstimatorCore(self.ctx.scenario.ekf, tuple(odom[:3]))
            self.ctx.log.warning("joined at tick %d: re-initialised every estimate from the latest "
                                 "odometry (%.2f, %.2f, %.2f)", tick, *odom[:3])
        self.fresh = False
        if self.ctx.args.realtime and self.handled >= 0:
            # realtime hands over the newest clock: the ticks this process was late for are
            # predicted through without inputs, else the motion over them is lost (~0.2 m a run)
            for _ in range(tick - self.handled - 1):
                self.core.step(None, None, cmd)
        self.handled = tick
        states, report = self.core.step(odom, gyro, cmd)
        log = self.ctx.log
        for sensor in report.rejected:
            self.ctx.drops.drop(f"gated_{sensor}", f"{sensor} innovation outside the "
                                f"{self.core.params.gate_probability} gate at tick {tick}")
        for sensor in report.went_silent:
            log.warning("%s silent for %.2f s at tick %d: EKF predicting without it", sensor,
                        self.core.params.silent_after_s, tick)
        for sensor in report.recovered:
            log.info("%s back at tick %d", sensor, tick)
        if report.reset:
            log.error("EKF reset at tick %d: %s", tick, report.reset)
        self.ctx.stats["ekf"] = self.core.stats()
        out = []
        for mode, (x, P) in states.items():
            pose_cov, twist_cov = odometry_covariances(P)
            out.append((f"estimate/{mode}", messages.odometry(ns, *x, pose_cov=pose_cov,
                                                              twist_cov=twist_cov)))
        if tick % LIVE_EVERY_TICKS == 0:
            self._log(states)
        return out

    def _log(self, states: dict) -> None:
        pts = [[x[0], x[1], 0.05] for x, _ in states.values()]
        self.ctx.rerun.points("world/estimates", pts, radii=0.05, labels=list(states),
                              colors=[[40, 200, 40], [40, 120, 255], [200, 40, 200]])
        self.ctx.rerun.scalars("metrics/ekf/gyro_bias", [float(self.core.ekf.x[BIAS])])


def main(argv=None) -> int:
    from zenav.common.runtime.node import run_process

    return run_process("estimator", __doc__, Shell, argv)

