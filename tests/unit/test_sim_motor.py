"""processes/sim/motor.py, the wheels' drives, against their own equations: the PI speed loop's step
response, its torque limit, slip on a hard start, the settled start, what is mounted collides."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.load import load
from zenav.processes.sim.core import SimCore
from zenav.processes.sim.mjcf import build_spec, wheel_inertia
from zenav.processes.sim.motor import WheelDrives, mismatch_gains, speed_loop, tuning_inertia

CLEAN = {"noise.profile": "none"}


def held_robot(extra_armature_kgm2: float = 0.0):
    """The default robot held 0.5 m above the floor (chassis welded to the world), its wheels free;
    (model, data, drives tuned as SimCore tunes them, the nominal wheel's inertia)."""
    scenario = load("default", CLEAN)
    spec = build_spec(scenario)
    spec.delete(spec.joint("root"))
    chassis = spec.body("chassis")
    chassis.pos = [chassis.pos[0], chassis.pos[1], 0.5]
    for side in ("left", "right"):
        spec.joint(f"wheel_{side}").armature += extra_armature_kgm2
    for name in ("wheel_left", "wheel_right", "caster_front", "caster_rear"):
        # welded to the world the chassis is no longer their parent body, whose contacts are skipped
        spec.geom(name).contype = spec.geom(name).conaffinity = 0
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    j_wheel = wheel_inertia(model, "left") - extra_armature_kgm2
    drives = WheelDrives(speed_loop(scenario.robot, j_wheel), mismatch_gains(scenario.robot))
    return model, data, drives, j_wheel, scenario.robot


def spin(model, data, drives, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(speeds, torques), (steps, 2) each, of the wheels under the drives, one row per physics step."""
    dofs = [model.joint(f"wheel_{s}").dofadr[0] for s in ("left", "right")]
    speeds, torques = [], []
    for _ in range(steps):
        data.ctrl[:] = drives.torque(data.qvel[dofs], model.opt.timestep)
        mujoco.mj_step(model, data)
        speeds.append(data.qvel[dofs].copy())
        torques.append(data.actuator_force.copy())
    return np.array(speeds), np.array(torques)


def test_a_wheel_carrying_the_tuning_inertia_follows_the_critically_damped_step_response():
    # held, with armature making up the robot's share: the wheel is the loaded wheel the gains were
    # tuned on, so omega / ref = 1 - exp(-t/tau) (1 - t/tau)
    robot = load("default", CLEAN).robot
    j_wheel = held_robot()[3]
    extra = tuning_inertia(robot, j_wheel) - j_wheel
    model, data, drives, _, robot = held_robot(extra)
    tau, dt = robot.motor_time_constant_s, model.opt.timestep
    ref = 0.8 * robot.motor_torque_limit_nm / drives.loop.kp_nms  # below the torque limit throughout
    drives.command(ref, ref)
    speeds, torques = spin(model, data, drives, round(10 * tau / dt))
    t = dt * np.arange(1, len(speeds) + 1)
    expected = (1 - np.exp(-t / tau) * (1 - t / tau))[:, None] * drives.reference
    # the torque is held over each step (a sampled loop): the response lags by up to one step, an
    # error of at most dt x the steepest slope, 2 ref / tau at t = 0
    assert np.abs(speeds - expected).max() <= dt * 2 / tau * ref
    assert np.abs(torques).max() < robot.motor_torque_limit_nm
    peak = int(np.argmax(speeds[:, 0]))
    assert t[peak] == pytest.approx(2 * tau, abs=2 * dt)  # the overshoot of exp(-2) at 2 tau
    assert speeds[peak, 0] / drives.reference[0] == pytest.approx(1 + math.exp(-2), abs=dt * 2 / tau)
    # the left/right mismatch: each wheel settles on its own share of the reference
    assert speeds[-1] / ref == pytest.approx(mismatch_gains(robot), abs=2e-3)


def test_a_free_wheel_accelerates_at_the_torque_limit_over_its_inertia_and_never_beyond_it():
    model, data, drives, j_wheel, robot = held_robot()
    limit = robot.motor_torque_limit_nm
    top = 2.0 / robot.wheel_radius_m  # [rad/s] full speed
    drives.command(top, top)
    speeds, torques = spin(model, data, drives, 120)
    assert np.abs(torques).max() <= limit + 1e-9
    assert np.all(np.abs(torques[0]) == pytest.approx(limit))
    # the first step: omega = limit dt / J, J with the joint damping b that the implicit integrator
    # adds as b dt (0.05 N m s: 0.2 % of J)
    dt, b = model.opt.timestep, model.dof_damping[model.joint("wheel_left").dofadr[0]]
    assert speeds[0] / dt == pytest.approx(np.full(2, limit / (j_wheel + b * dt)), rel=1e-9)
    assert speeds[-1] == pytest.approx(drives.reference, rel=1e-3)  # and the loop settles, stable


def test_a_hard_start_spins_the_wheels_faster_than_the_robot_goes():
    # a step to full speed with the acceleration limiter bypassed: the drives' 20 N m (143 N at the
    # rim) are more than the tread can pass on (0.6 x the wheels' share of the weight), so the wheels
    # spin up ahead of the chassis, which accelerates at no more than mu g
    s = load("default", {**CLEAN, "robot.max_linear_accel_mps2": 1000.0})
    core = SimCore(s, np.random.default_rng(0))
    r = s.robot.wheel_radius_m
    rim, ground = [], []
    for _ in range(12):
        core.step(2.0, 0.0)
        rim.append(r * core.data.qvel[core._wheel_dofs].mean())
        ground.append(core.ground_truth()[3])
    rim, ground = np.array(rim), np.array(ground)
    assert (rim - ground).max() > 0.5  # [m/s] slipping, not creeping
    assert ground[-1] / (12 * DT_S) <= 0.6 * 9.81
    # the same start through the limiter (2 m/s^2) does not slip: its force is well within traction
    core = SimCore(load("default", CLEAN), np.random.default_rng(0))
    for _ in range(12):
        core.step(2.0, 0.0)
    rim = r * core.data.qvel[core._wheel_dofs].mean()
    assert abs(rim - core.ground_truth()[3]) < 0.02 * rim


@pytest.mark.parametrize("name", ["default", "study"])
def test_the_robot_starts_at_rest_at_the_start_pose_and_then_goes_as_fast_as_its_wheels_turn(name):
    s = load(name, {"noise.profile": "realistic"})
    core = SimCore(s, np.random.default_rng(0))
    truth, d = core.ground_truth(), core.data
    assert truth[:3] == pytest.approx(np.array(s.start_pose), abs=1e-12)
    assert np.abs(d.qvel).max() == 0.0 and abs(d.qpos[2]) < 1e-3  # at rest, on the floor
    assert core.settle_ticks < 60  # it came to rest in its own time, not at the cap
    # steady driving: ground-truth speed within 2 % of the wheels' rim speed (the true radii)
    radii = s.robot.wheel_radius_m * (1 + np.array([s.noise.wheel_radius_error_left,
                                                    s.noise.wheel_radius_error_right]))
    for k in range(150):
        core.step(0.8, 0.0)
        if k >= 60:  # 1 s: past the ramp (0.4 s) and the speed loop's settling (~6 tau)
            rim = float(np.mean(radii * core.data.qvel[core._wheel_dofs]))
            assert abs(core.ground_truth()[3] - rim) <= 0.02 * rim


def test_with_its_standard_load_the_robot_still_accelerates_at_its_limit():
    # 50 kg on the chassis: 103 kg at 2 m/s^2 needs ~15.5 N m a wheel, under the 20 N m limit
    s = load("default", {**CLEAN, "robot.payload_kg": 50.0})
    core = SimCore(s, np.random.default_rng(0))
    assert core.model.body_subtreemass[core._chassis] == pytest.approx(s.robot.mass_kg + 50.0)
    v, torque = [], []
    for _ in range(48):  # the ramp to 0.8 m/s at 2 m/s^2 takes 0.4 s (24 ticks)
        core.step(0.8, 0.0)
        v.append(core.ground_truth()[3])
        torque.append(np.abs(core.data.ctrl).max())
    assert max(torque) < s.robot.motor_torque_limit_nm  # never at the limit: it can follow the ramp
    # 1.9 times the tuning inertia: the poles move to (-0.53 +- 0.50j) / tau, still settled by 0.8 s
    assert v[-1] == pytest.approx(0.8, rel=0.02)


def raised_forks(lidar3d: bool):
    """forks_3d with the forks at 0.32 m: above the chassis (0.28 m), across the mast's height."""
    s = load("forks_3d", {**CLEAN, "start": [4.5, 4.0, 0.0], **({} if lidar3d else {"sensors.lidar3d": None})})
    fork = dataclasses.replace(s.world.forklifts[0], fork_height_m=0.32)
    return dataclasses.replace(s, world=dataclasses.replace(s.world, forklifts=(fork,)))


def test_the_3d_lidar_mast_hits_raised_forks_the_chassis_passes_under():
    hits = {}
    for fitted in (True, False):
        core = SimCore(raised_forks(fitted), np.random.default_rng(0))
        for _ in range(150):
            core.step(0.8, 0.0)
        hits[fitted] = {name for _, name in core.collisions}
    assert any("fork" in n for n in hits[True]), hits
    assert hits[False] == set()
