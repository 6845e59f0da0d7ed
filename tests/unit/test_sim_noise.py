"""Noise profiles, measured on the real SimCore (seeded): the statistics of what the sensors report
match the configured values within sampling error (bounds are ~4-5 sigma of the estimator used)."""

from __future__ import annotations

import math

import numpy as np

from zenav.common.scenario.config import with_overrides
from zenav.common.geometry import wrap_angle
from zenav.processes.sim.noise import WheelOdometry, quantise
from zenav.common.scenario.load import load
from zenav.common.scenario.params import Noise
from zenav.processes.sim.core import SimCore


def core_with(noise: dict, scenario: str = "study", seed: int = 7) -> SimCore:
    """The scenario's SimCore with these noise parameters and matched wheel drives (the drives' gain
    mismatch is an actuator error, not the sensors' noise measured here)."""
    s = load(scenario, {"noise.profile": noise.pop("profile", "none"), "sensors.camera": None,
                        "robot.motor_gain_mismatch": 0.0, **{f"noise.{k}": v for k, v in noise.items()}})
    return SimCore(s, np.random.default_rng(seed))


def mean_ok(samples: np.ndarray, expected: float, sigma: float) -> bool:
    return abs(float(np.mean(samples)) - expected) < 4.5 * sigma / math.sqrt(len(samples))


def std_ok(samples: np.ndarray, sigma: float) -> bool:
    # the sample std of n normal draws has relative standard error ~ 1/sqrt(2n)
    return abs(float(np.std(samples)) / sigma - 1.0) < 4.5 / math.sqrt(2 * len(samples))


def test_study_profile_is_white_noise_on_the_odometry_pose_and_twist():
    core = core_with({"profile": "study"})
    n = core.scenario.noise
    err = []
    for k in range(2400):
        core.step(0.3 if k < 1200 else 0.0, 0.6)
        f = core.sense(False)
        e = f.odom - f.ground_truth
        e[2] = wrap_angle(e[2])
        err.append(e)
    err = np.array(err)
    for i, sigma in enumerate([n.odom_xy_sigma_m, n.odom_xy_sigma_m, n.odom_yaw_sigma_rad,
                               n.odom_v_sigma_mps, n.odom_w_sigma_radps]):
        assert mean_ok(err[:, i], 0.0, sigma), i
        assert std_ok(err[:, i], sigma), i
    # white, not a random walk: the error does not grow along the run
    assert abs(np.std(err[:1200, 0]) / np.std(err[1200:, 0]) - 1) < 0.2
    assert abs(np.corrcoef(err[:-1, 0], err[1:, 0])[0, 1]) < 0.1


def test_gyro_and_accelerometer_bias_and_white_noise():
    core = core_with({"gyro_sigma_radps": 0.02, "gyro_bias_radps": 0.05, "accel_sigma_mps2": 0.1,
                      "accel_bias_mps2": -0.3})
    gyro, accel = [], []
    for _ in range(3000):
        truth_g = core.data.sensordata[core._gyro:core._gyro + 3].copy()
        truth_a = core.data.sensordata[core._accel:core._accel + 3].copy()
        f = core.sense(False)
        gyro.append(f.gyro - truth_g)
        accel.append(f.accel - truth_a)
        core.step(0.0, 0.0)
    gyro, accel = np.array(gyro), np.array(accel)
    for axis in range(3):
        assert mean_ok(gyro[:, axis], 0.05, 0.02) and std_ok(gyro[:, axis], 0.02)
        assert mean_ok(accel[:, axis], -0.3, 0.1) and std_ok(accel[:, axis], 0.1)


def test_gyro_bias_random_walk_spreads_as_walk_times_sqrt_time():
    walk = 0.002  # [rad/s/sqrt(s)]
    core = core_with({"gyro_bias_walk_radps_sqrt_s": walk})
    bias = []
    for _ in range(3000):
        truth = core.data.sensordata[core._gyro:core._gyro + 3].copy()
        bias.append(core.sense(False).gyro - truth)
        core.step(0.0, 0.0)
    steps = np.diff(np.array(bias), axis=0).ravel()  # with no white noise: the walk's increments
    dt = 1 / 60
    assert mean_ok(steps, 0.0, walk * math.sqrt(dt)) and std_ok(steps, walk * math.sqrt(dt))
    # the drift itself: 3 axes x 3000 ticks end where a walk of that density ends
    end = np.array(bias)[-1]
    assert np.all(np.abs(end) < 5 * walk * math.sqrt(3000 * dt))


def test_lidar_range_noise_and_dropouts():
    sigma, p = 0.02, 0.05
    noisy = core_with({"lidar_range_sigma_m": sigma, "lidar_dropout_prob": p})
    clean = core_with({})
    ref = clean.sense(True).scan
    seen = np.isfinite(ref)
    errs, dropped, total = [], 0, 0
    for _ in range(60):
        scan = noisy.sense(True).scan
        ok = seen & np.isfinite(scan)
        errs.append(scan[ok] - ref[ok])
        dropped += int((seen & ~np.isfinite(scan)).sum())
        total += int(seen.sum())
    errs = np.concatenate(errs)
    assert mean_ok(errs, 0.0, sigma) and std_ok(errs, sigma)
    rate = dropped / total
    assert abs(rate - p) < 4.5 * math.sqrt(p * (1 - p) / total)


def drive(core: SimCore, v: float, w: float, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """Odometry of the core (profiled) and of a noise-free odometry on the same wheel angles."""
    ref = WheelOdometry(Noise(profile="none"), core.scenario.robot, core.scenario.start_pose, core._encoders(),
                        np.random.default_rng(0))
    odom, clean = [], []
    for _ in range(ticks):
        core.step(v, w)
        odom.append(core.odom.copy())
        clean.append(ref.update(core._encoders(), 1 / 60).copy())
    return np.array(odom), np.array(clean)


def test_encoder_quantisation_is_whole_counts():
    counts = 512
    angles = np.random.default_rng(1).uniform(-50, 50, 1000)
    q = quantise(angles, counts)
    step = 2 * math.pi / counts
    assert np.allclose(np.round(q / step) * step, q, atol=1e-9)
    assert np.all((angles - q >= -1e-12) & (angles - q < step))
    core = core_with({"encoder_counts_per_rev": counts})
    odom, clean = drive(core, 0.5, 0.0, 300)
    # per-tick distance is a whole number of counts times R/2 (both wheels) ...
    ds = odom[:, 3] / 60
    unit = core.scenario.robot.wheel_radius_m * step / 2
    assert np.allclose(np.round(ds / unit) * unit, ds, atol=1e-9)
    # ... and quantisation does not accumulate: the distance error stays within one count per wheel
    dist = lambda o: np.sum(np.abs(o[:, 3])) / 60  # noqa: E731
    assert abs(dist(odom) - dist(clean)) <= 2 * unit + 1e-9


def test_wheel_radius_error_moves_the_robot_and_the_odometry_does_not_see_it():
    el, er = 0.01, -0.02

    def run(noise):
        core = core_with(noise)
        truth, odom = [core.ground_truth()], []
        for _ in range(400):
            core.step(0.6, 0.0)
            truth.append(core.ground_truth())
            odom.append(core.odom.copy())
        return core, np.array(truth), np.array(odom)

    core, truth, odom = run({"wheel_radius_error_left": el, "wheel_radius_error_right": er})
    _, plain, _ = run({})
    r = core.scenario.robot
    arc = np.hypot(*np.diff(truth[:, :2], axis=0).T).sum()
    plain_arc = np.hypot(*np.diff(plain[:, :2], axis=0).T).sum()
    # the wheels are built R (1 + e): for the same wheel angles the robot rolls (1 + mean e) further
    assert math.isclose(arc / plain_arc, 1 + (el + er) / 2, rel_tol=1e-3)
    # and turns by R (e_r dphi_r - e_l dphi_l) / L, dphi ~ ds / R straight ahead; the odometry,
    # which assumes R, reports the commanded straight line
    odom_dist = np.sum(odom[:, 3]) / 60
    expected = (er - el) * odom_dist / r.wheel_separation_m
    turned = wrap_angle(truth[-1, 2] - truth[0, 2]) - wrap_angle(plain[-1, 2] - plain[0, 2])
    assert abs(turned - expected) < 0.05 * abs(expected)
    assert abs(wrap_angle(odom[-1, 2] - truth[0, 2])) < 0.1 * abs(expected)


def test_slip_on_turns_over_reports_rotation():
    frac, sig = 0.05, 0.02
    core = core_with({"slip_turn_fraction": frac, "slip_turn_sigma": sig})
    odom, clean = drive(core, 0.0, 1.5, 900)
    turning = np.abs(clean[:, 4]) > 0.5
    ratio = odom[turning, 4] / clean[turning, 4]
    assert mean_ok(ratio, 1 + frac, sig) and std_ok(ratio, sig)
    # while driving straight slip adds nothing
    core = core_with({"slip_turn_fraction": frac, "slip_turn_sigma": sig})
    odom, clean = drive(core, 0.5, 0.0, 120)
    assert np.allclose(odom[:, 3], clean[:, 3], atol=1e-6)


def test_none_profile_reports_the_truth_and_realistic_does_not():
    core = core_with({})
    f = core.sense(True)
    truth = core.data.sensordata[core._gyro:core._gyro + 3]
    assert np.array_equal(f.gyro, truth)
    noisy = core_with({"profile": "realistic"})
    g = noisy.sense(True)
    assert not np.array_equal(g.gyro, truth)
    assert np.isinf(g.scan).sum() >= np.isinf(f.scan).sum()


def test_a_seed_gives_the_same_noise():
    a, b = core_with({"profile": "realistic"}, seed=3), core_with({"profile": "realistic"}, seed=3)
    for _ in range(60):
        a.step(0.5, 0.5)
        b.step(0.5, 0.5)
    fa, fb = a.sense(True), b.sense(True)
    assert np.array_equal(fa.odom, fb.odom) and np.array_equal(fa.scan, fb.scan)
    assert np.array_equal(fa.gyro, fb.gyro)


def test_profiles_override_single_parameters_from_code():
    s = load("study")
    s2 = with_overrides(s, {"noise.gyro_sigma_radps": 0.5}, "test")
    assert s2.noise.gyro_sigma_radps == 0.5 and s2.noise.odom_xy_sigma_m == s.noise.odom_xy_sigma_m
