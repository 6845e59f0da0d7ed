"""The sim's watchdog brake on the pure core (MuJoCo, no bus): what the robot's ground truth does
when the commands stop while it cruises. The real-run check is tests/integration/test_watchdog.py."""

from __future__ import annotations

import math

import numpy as np

from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.load import load
from zenav.processes.sim.core import WATCHDOG_DECEL_SHARE, SimCore, watchdog_command

HALF_WINDOW = 2  # [ticks] central difference over 5 ticks, as in the integration test


def brake_from_cruise(command) -> np.ndarray:
    """Ground-truth forward speed [m/s] per tick: 100 ticks at 0.8 m/s, then 90 under `command`."""
    sc = load("default")
    core = SimCore(sc, np.random.default_rng(0))
    for _ in range(100):
        core.step(0.8, 0.2)
    v = [core.ground_truth()[3]]
    for _ in range(90):
        core.step(*command(core))
        v.append(core.ground_truth()[3])
    return np.array(v)


def peak_decel(v: np.ndarray) -> float:
    n = HALF_WINDOW
    return float((-(v[2 * n:] - v[:-2 * n]) / (2 * n * DT_S)).max())


def test_the_watchdog_brake_stays_within_the_decel_limit_and_does_not_roll_back():
    robot = load("default").robot
    v = brake_from_cruise(lambda core: watchdog_command(core.drive.v, robot))
    assert peak_decel(v) <= robot.max_linear_decel_mps2 * 1.02
    assert peak_decel(v) >= 0.9 * WATCHDOG_DECEL_SHARE * robot.max_linear_decel_mps2
    stopped = int(np.flatnonzero(np.abs(v) < 0.02)[0])
    assert stopped * DT_S <= 0.8 / (WATCHDOG_DECEL_SHARE * robot.max_linear_decel_mps2) + 0.1
    assert v.min() > -0.01  # no rocking backwards once stopped
    assert abs(v[-1]) < 1e-3


def test_braking_the_wheels_at_the_full_limit_overshoots_the_limit_as_the_speed_loop_does():
    # why the watchdog keeps a margin: a ramp to zero at exactly the limit (what cmd (0, 0) through
    # DiffDrive.limit gives) ends in the speed loop's overshoot (processes/sim/motor.py): its
    # closed loop (1 + 2 tau s) / (1 + tau s)^2 answers the end of a deceleration a with a peak of
    # (1 + e^-2) a, and its speed dips to -a tau / e before it comes back to rest
    robot = load("default").robot
    a, tau = robot.max_linear_decel_mps2, robot.motor_time_constant_s
    v = brake_from_cruise(lambda core: (0.0, 0.0))
    # 5 % for the 5-tick central difference, which flattens the peak, and the chassis' pitch
    assert abs(peak_decel(v) / a - (1 + math.exp(-2))) < 0.05
    # castor drag (~4 N on 53 kg) takes up to a quarter of the dip in the ~tau it lasts
    assert -a * tau / math.e <= v.min() <= -0.75 * a * tau / math.e
