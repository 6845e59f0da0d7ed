"""The wheels' drives: each hub motor under a PI speed loop with a torque limit.

Pure numpy. Each physics substep, each wheel's drive turns its speed reference into the motor's
torque from the wheel's measured speed omega [rad/s] (the joint's, as the drive's encoder sees it):

    torque = clip(kp (ref - omega) + ki * integral(ref - omega) dt, -limit, limit).

The gains are tuned on the empty robot's inertia seen by one wheel driving straight,
J = J_wheel + (m / 2) R^2: then the closed loop, J omega' = torque, is critically damped with both
poles at -1/tau,

    kp = 2 J / tau,  ki = J / tau^2,  step response omega / ref = 1 - exp(-t/tau) (1 - t/tau),

which reaches the reference at t = tau, overshoots by exp(-2) (13.5 %) at 2 tau and tracks a ramp
without lag. A payload, a turn (the robot's yaw inertia) or a slipping or lifted wheel changes J, so
the same gains respond otherwise, as a real drive tuned once does. The torque is computed from the
speed at the start of the substep and held over it (a sampled loop), stable while kp dt < 2 J:
with the defaults kp dt / J_wheel is 0.9 even for a wheel spinning free. While the torque is at its
limit pushing the way the error asks, the integral stops (anti-windup).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SpeedLoop:
    """One wheel drive's PI gains and limit."""

    kp_nms: float  # [N m s/rad]
    ki_nm: float  # [N m/rad]
    torque_limit_nm: float  # [N m]


def tuning_inertia(robot, wheel_inertia_kgm2: float) -> float:
    """[kg m^2] inertia one wheel drives when the empty robot goes straight: its own (about the axle)
    plus half the robot's mass at the wheel radius (kinetic energy m v^2 / 2 shared by two wheels)."""
    return wheel_inertia_kgm2 + robot.mass_kg / 2 * robot.wheel_radius_m**2


def speed_loop(robot, wheel_inertia_kgm2: float) -> SpeedLoop:
    """The PI gains for both poles at -1 / robot.motor_time_constant_s on tuning_inertia."""
    j, tau = tuning_inertia(robot, wheel_inertia_kgm2), robot.motor_time_constant_s
    return SpeedLoop(kp_nms=2 * j / tau, ki_nm=j / tau**2, torque_limit_nm=robot.motor_torque_limit_nm)


def mismatch_gains(robot) -> np.ndarray:
    """(left, right) factors on the speed references: 1 -+ motor_gain_mismatch / 2."""
    g = robot.motor_gain_mismatch
    return np.array([1.0 - g / 2, 1.0 + g / 2])


class WheelDrives:
    """The two drives: speed references and integrals.

    `command(left, right)` sets the references [rad/s] (the gain mismatch applied); each substep
    `torque(omega, dt)` takes the measured wheel speeds and returns the motors' torques [N m]."""

    def __init__(self, loop: SpeedLoop, gains: np.ndarray):
        self.loop = loop
        self.gains = np.asarray(gains, dtype=float)
        self.reference = np.zeros(2)  # [rad/s]
        self.integral = np.zeros(2)  # [N m] ki * integral of the speed error

    def command(self, left_radps: float, right_radps: float) -> None:
        self.reference = self.gains * np.array([left_radps, right_radps])

    def torque(self, omega: np.ndarray, dt: float) -> np.ndarray:
        """(left, right) torques [N m] for the next `dt` [s] from the wheels' speeds now."""
        lp = self.loop
        err = self.reference - np.asarray(omega, dtype=float)
        raw = lp.kp_nms * err + self.integral
        out = np.clip(raw, -lp.torque_limit_nm, lp.torque_limit_nm)
        winding_up = (out != raw) & (err * raw > 0)
        self.integral = np.where(winding_up, self.integral, self.integral + lp.ki_nm * err * dt)
        return out
