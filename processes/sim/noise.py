"""Sensor noise models, one per sensor, driven by a scenario's `Noise` parameters.

Pure numpy; every draw comes from the generator passed in, so a seeded run is the same run. The
profiles (common/scenario/params.py NOISE_PROFILES) only choose parameter values; the models below apply
whatever is non-zero:

- wheel odometry from the encoders: quantisation to `encoder_counts_per_rev`, white noise on each
  wheel's angle increment, slip on turns (the differential part of the increments over-reported by
  `slip_turn_fraction`, plus `slip_turn_sigma` of it as noise). A wheel-radius error is not an
  odometry error here but the wheel's: processes/sim/mjcf.py builds each wheel R (1 + e), and both the
  drive's command conversion and the odometry assume R, so the robot drifts off its commands and
  the odometry does not see it (as on a real robot, where dead reckoning shares the error);
- or, with `odom_from = "ground_truth"` (the study's simulation), the true pose and twist plus
  white noise, which does not accumulate;
- gyro and accelerometer: white noise, a constant bias, and a bias random walk (rate random walk:
  the bias changes by N(0, walk^2 dt) each tick, so after T seconds its spread is walk * sqrt(T));
- 2D/3D LiDAR: white range noise and dropouts (no return, REP 117 +inf).
"""

from __future__ import annotations

import math

import numpy as np


def quantise(angle_rad: np.ndarray, counts_per_rev: int) -> np.ndarray:
    """Encoder reading [rad] of the true wheel angles: whole counts only (0 = no quantisation)."""
    if counts_per_rev <= 0:
        return np.asarray(angle_rad, dtype=float)
    step = 2 * math.pi / counts_per_rev
    return np.floor(np.asarray(angle_rad) / step) * step


class WheelOdometry:
    """Dead-reckons (x, y, yaw, v, w) from wheel angles, with the configured encoder errors.

    `update(angles, dt)` takes the true wheel angles (left, right) [rad] at the new tick."""

    def __init__(self, noise, robot, start_xyyaw, angles0: np.ndarray, rng: np.random.Generator):
        self.noise, self.robot, self.rng = noise, robot, rng
        self._prev = quantise(angles0, noise.encoder_counts_per_rev)
        self.state = np.array([*start_xyyaw, 0.0, 0.0], dtype=float)

    def increments(self, angles: np.ndarray) -> np.ndarray:
        """(left, right) wheel angle increments [rad] as the odometry sees them this tick."""
        n = self.noise
        reading = quantise(angles, n.encoder_counts_per_rev)
        dphi = reading - self._prev
        self._prev = reading
        if n.encoder_sigma_rad > 0:
            dphi = dphi + self.rng.normal(0.0, n.encoder_sigma_rad, 2)
        if n.slip_turn_fraction != 0 or n.slip_turn_sigma > 0:
            mean, diff = (dphi[0] + dphi[1]) / 2, (dphi[1] - dphi[0]) / 2
            gain = 1.0 + n.slip_turn_fraction
            if n.slip_turn_sigma > 0:
                gain += self.rng.normal(0.0, n.slip_turn_sigma)
            dphi = np.array([mean - gain * diff, mean + gain * diff])
        return dphi

    def update(self, angles: np.ndarray, dt: float) -> np.ndarray:
        """Midpoint-rule dead reckoning of this tick's increments; returns the new state (5,)."""
        from zenav.common.geometry import wrap_angle

        r = self.robot
        dphi = self.increments(angles)
        ds = r.wheel_radius_m * (dphi[0] + dphi[1]) / 2
        dyaw = r.wheel_radius_m * (dphi[1] - dphi[0]) / r.wheel_separation_m
        x, y, yaw = self.state[:3]
        mid = yaw + dyaw / 2
        self.state = np.array([x + ds * math.cos(mid), y + ds * math.sin(mid), wrap_angle(yaw + dyaw),
                               ds / dt, dyaw / dt])
        return self.state


def pose_noise(noise, truth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The study's odometry: true (x, y, yaw, v, w) plus white noise on each component."""
    from zenav.common.geometry import wrap_angle

    sig = np.array([noise.odom_xy_sigma_m, noise.odom_xy_sigma_m, noise.odom_yaw_sigma_rad,
                    noise.odom_v_sigma_mps, noise.odom_w_sigma_radps])
    out = np.asarray(truth, dtype=float) + rng.normal(0.0, 1.0, 5) * sig
    out[2] = wrap_angle(out[2])
    return out


class BiasedSensor:
    """A 3-axis inertial sensor: reading = truth + bias + white; the bias random-walks.

    bias0 and walk per axis; `read(truth, dt)` advances the bias one tick and returns the reading."""

    def __init__(self, sigma: float, bias0: float, walk_per_sqrt_s: float, rng: np.random.Generator):
        self.sigma, self.walk, self.rng = sigma, walk_per_sqrt_s, rng
        self.bias = np.full(3, float(bias0))

    def read(self, truth: np.ndarray, dt: float) -> np.ndarray:
        if self.walk > 0:
            self.bias = self.bias + self.rng.normal(0.0, self.walk * math.sqrt(dt), 3)
        white = self.rng.normal(0.0, self.sigma, 3) if self.sigma > 0 else 0.0
        return np.asarray(truth, dtype=float) + self.bias + white


def lidar_ranges(noise, ranges: np.ndarray, hit: np.ndarray, range_min: float,
                 rng: np.random.Generator) -> np.ndarray:
    """Ranges [m] with white noise on every return and dropouts; no return (or dropped) = +inf."""
    out = np.asarray(ranges, dtype=float).copy()
    hit = hit.copy()
    if noise.lidar_dropout_prob > 0:
        hit &= rng.random(len(out)) >= noise.lidar_dropout_prob
    if noise.lidar_range_sigma_m > 0:
        out[hit] += rng.normal(0.0, noise.lidar_range_sigma_m, int(hit.sum()))
    out[~hit] = np.inf
    return np.maximum(out, range_min, where=hit, out=out)


def odom_variances(noise, robot, dt: float) -> tuple[float, float, float, float]:
    """Nominal per-tick variances (xy [m^2], yaw [rad^2], v [m^2/s^2], w [rad^2/s^2]) of the odometry
    message, for its covariance fields."""
    if noise.odom_from == "ground_truth":
        return (noise.odom_xy_sigma_m**2, noise.odom_yaw_sigma_rad**2, noise.odom_v_sigma_mps**2,
                noise.odom_w_sigma_radps**2)
    q = 2 * math.pi / noise.encoder_counts_per_rev if noise.encoder_counts_per_rev > 0 else 0.0
    wheel = (robot.wheel_radius_m**2) * (noise.encoder_sigma_rad**2 + q * q / 12)  # [m^2] per wheel
    ds_var = wheel / 2
    dyaw_var = 2 * wheel / robot.wheel_separation_m**2
    return ds_var, dyaw_var, ds_var / dt**2, dyaw_var / dt**2
