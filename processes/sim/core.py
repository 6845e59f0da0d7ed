"""The sim's core: the robot's physics in its warehouse and what its sensors report.

MuJoCo and numpy only: no bus, no logging, no wall clock; randomness comes from the generator
passed in, so a seeded run is the same run. One tick is DT_S of physics (several MuJoCo substeps)
under a (v, w) command that the differential drive limits and the wheel drives (processes/sim/motor.py)
follow; the shell (processes/sim/shell.py) turns each tick's Frame into messages. The robot starts
settled: resting on its wheels and castors at the start pose, at rest.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import mujoco
import numpy as np

from zenav.common.geometry import wrap_angle, yaw_from_quat
from zenav.common.protocol.clock import DT_S
from zenav.common.scenario.params import Scenario
from zenav.processes.sim.mjcf import OBSTACLE_GROUP, build_model, wheel_inertia
from zenav.processes.sim.motor import WheelDrives, mismatch_gains, speed_loop
from zenav.processes.sim.noise import BiasedSensor, WheelOdometry, lidar_ranges, odom_variances, pose_noise


@dataclass
class DiffDrive:
    """The study's differential controller: speed and rate limits, then wheel speeds from (v, w)."""

    robot: object  # RobotParams
    v: float = 0.0  # [m/s] velocity being applied after limits
    w: float = 0.0  # [rad/s]

    def limit(self, v_cmd: float, w_cmd: float, dt: float) -> tuple[float, float]:
        r = self.robot
        v_cmd = float(np.clip(v_cmd, -r.max_linear_speed_mps, r.max_linear_speed_mps))
        w_cmd = float(np.clip(w_cmd, -r.max_angular_speed_radps, r.max_angular_speed_radps))
        speeding_up = abs(v_cmd) > abs(self.v) and v_cmd * self.v >= 0
        dv_max = (r.max_linear_accel_mps2 if speeding_up else r.max_linear_decel_mps2) * dt
        self.v += float(np.clip(v_cmd - self.v, -dv_max, dv_max))
        dw_max = r.max_angular_accel_radps2 * dt
        self.w += float(np.clip(w_cmd - self.w, -dw_max, dw_max))
        return self.v, self.w

    def wheel_speeds(self) -> tuple[float, float]:
        """(left, right) [rad/s]: v_r = (2v + wL)/(2R), v_l = (2v - wL)/(2R)."""
        L, R = self.robot.wheel_separation_m, self.robot.wheel_radius_m
        return (2 * self.v - self.w * L) / (2 * R), (2 * self.v + self.w * L) / (2 * R)


@dataclass
class Frame:
    """What the sensors report at one tick. Poses are (x [m], y [m], yaw [rad]), twists (v, w)."""

    tick: int
    ground_truth: np.ndarray  # (x, y, yaw, v, w)
    odom: np.ndarray  # (x, y, yaw, v, w), from the noisy encoders (or noisy truth, study profile)
    gyro: np.ndarray  # (3,) [rad/s]
    accel: np.ndarray  # (3,) [m/s^2]
    scan: np.ndarray | None = None  # (beams,) [m], inf where nothing is hit
    points: np.ndarray | None = None  # (N, 3) [m] 3D LiDAR returns in base_link, when fitted
    image: np.ndarray | None = None  # (H, W, 3) uint8 front camera, when fitted and renderable
    new_contacts: list[str] = field(default_factory=list)


SETTLE_SPEED = 1e-4  # [m/s, rad/s] every joint velocity below this: the robot is at rest
SETTLE_MAX_TICKS = 600  # [ticks] 10 s: a robot not at rest by then starts as it is
COLLISION_DEBOUNCE_TICKS = 30  # [ticks] 0.5 s apart from a geom before touching it again is a new event


class SimCore:
    """Physics, sensors and noise (processes/sim/noise.py). Pure: MuJoCo and numpy only, randomness from
    `rng`. The 3D LiDAR and the camera, when the scenario fits them, report on the scan's ticks."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator):
        self.scenario = scenario
        self.rng = rng
        self.model, self.mjcf = build_model(scenario)
        self.data = mujoco.MjData(self.model)
        self.substeps = max(1, round(DT_S / self.model.opt.timestep))
        self.drive = DiffDrive(scenario.robot)
        m = self.model
        # one drive tuning for both wheels: the nominal wheel's (a radius error changes its inertia a little)
        self.drives = WheelDrives(speed_loop(scenario.robot, wheel_inertia(m, "left")),
                                  mismatch_gains(scenario.robot))
        self._wheel_dofs = [m.joint("wheel_left").dofadr[0], m.joint("wheel_right").dofadr[0]]
        self._chassis = m.body("chassis").id
        robot_bodies = np.flatnonzero(m.body_rootid == self._chassis)  # chassis, wheels, castors
        self._robot_geom = np.isin(m.geom_bodyid, robot_bodies).tolist()  # by geom id
        # the odometry's covariances (constant), 6x6 pose and twist as its messages carry them
        xy_var, yaw_var, v_var, w_var = odom_variances(scenario.noise, scenario.robot, DT_S)
        self.odom_cov = (np.diag([xy_var, xy_var, 1e6, 1e6, 1e6, yaw_var]).ravel(),
                         np.diag([v_var, 1e6, 1e6, 1e6, 1e6, w_var]).ravel())
        self._floor = m.geom("floor").id
        self._enc = [m.sensor("encoder_left").adr[0], m.sensor("encoder_right").adr[0]]
        self._gyro = m.sensor("gyro").adr[0]
        self._accel = m.sensor("accel").adr[0]
        self._lidar_site = m.site("lidar").id
        lidar = scenario.sensors.lidar2d
        half = math.radians(lidar.fov_deg) / 2
        self.scan_angles = np.linspace(-half, half, lidar.beams)
        self._ray_dirs = np.column_stack((np.cos(self.scan_angles), np.sin(self.scan_angles),
                                          np.zeros(lidar.beams)))
        # rays see obstacles only (group 1): not the floor (group 0), not the robot (group 2)
        self._ray_group = np.zeros(6, np.uint8)
        self._ray_group[OBSTACLE_GROUP] = 1
        self._ray_geom = np.zeros(lidar.beams, np.int32)
        self._ray_dist = np.zeros(lidar.beams, np.float64)
        self.cloud_dirs = self._lidar3d_dirs()  # (N, 3) unit rays in base_link, or None
        self.settle_ticks = self._settle()
        noise = scenario.noise
        self.wheel_odometry = WheelOdometry(noise, scenario.robot, scenario.start_pose, self._encoders(), rng)
        self.gyro_model = BiasedSensor(noise.gyro_sigma_radps, noise.gyro_bias_radps,
                                       noise.gyro_bias_walk_radps_sqrt_s, rng)
        self.accel_model = BiasedSensor(noise.accel_sigma_mps2, noise.accel_bias_mps2,
                                        noise.accel_bias_walk_mps2_sqrt_s, rng)
        self.odom = self.wheel_odometry.state.copy()
        self._renderer = None
        self.camera_error: str | None = None  # why images cannot be rendered here (then none are)
        self._last_touch: dict[str, int] = {}  # geom name -> last tick in contact
        self.collisions: list[tuple[int, str]] = []  # (tick, name of what was hit)
        self.tick = 0

    def _settle(self) -> int:
        """Rest the robot on the floor before tick 0: step with the drives holding the wheels still
        until every velocity is below SETTLE_SPEED at the end of a tick, then put the chassis back
        at the start x, y and yaw (keeping the height, roll and pitch it settled to) at rest.
        Returns the ticks it took. Without it a run begins with the robot, built touching the
        floor, sinking into its soft contacts and onto its castor springs."""
        d = self.data
        mujoco.mj_forward(self.model, d)
        self.drives.command(0.0, 0.0)
        ticks = 0
        while ticks < SETTLE_MAX_TICKS:
            self._advance()
            ticks += 1
            if np.abs(d.qvel).max() < SETTLE_SPEED:
                break
        x, y, yaw = self.scenario.start_pose
        qw, qx, qy, qz = d.qpos[3:7]
        half = wrap_angle(yaw - yaw_from_quat(qx, qy, qz, qw)) / 2
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, np.array([math.cos(half), 0.0, 0.0, math.sin(half)]), d.qpos[3:7].copy())
        d.qpos[:2] = x, y
        d.qpos[3:7] = quat
        d.qvel[:] = 0.0
        d.time = 0.0
        mujoco.mj_forward(self.model, d)
        return ticks

    def _lidar3d_dirs(self) -> np.ndarray | None:
        l3 = self.scenario.sensors.lidar3d
        if l3 is None:
            return None
        elev = np.radians(np.linspace(l3.vertical_fov_deg[0], l3.vertical_fov_deg[1], l3.rings))
        azim = np.linspace(-math.pi, math.pi, l3.horizontal_samples, endpoint=False)
        e, a = np.meshgrid(elev, azim, indexing="ij")
        return np.column_stack(((np.cos(e) * np.cos(a)).ravel(), (np.cos(e) * np.sin(a)).ravel(),
                                np.sin(e).ravel()))

    def _encoders(self) -> np.ndarray:
        return self.data.sensordata[self._enc].copy()

    def ground_truth(self) -> np.ndarray:
        d = self.data
        qw, qx, qy, qz = d.qpos[3:7]  # MuJoCo quaternions are wxyz
        yaw = yaw_from_quat(qx, qy, qz, qw)
        v = d.qvel[0] * math.cos(yaw) + d.qvel[1] * math.sin(yaw)  # free joint: linear in world
        return np.array([d.qpos[0], d.qpos[1], yaw, v, d.qvel[5]])  # angular in body frame

    def sense(self, with_scan: bool) -> Frame:
        """The sensors at the current tick; the LiDARs and camera only when `with_scan`."""
        d = self.data
        gyro = self.gyro_model.read(d.sensordata[self._gyro:self._gyro + 3], DT_S)
        accel = self.accel_model.read(d.sensordata[self._accel:self._accel + 3], DT_S)
        truth = self.ground_truth()
        odom = pose_noise(self.scenario.noise, truth, self.rng) \
            if self.scenario.noise.odom_from == "ground_truth" else self.odom.copy()
        frame = Frame(self.tick, truth, odom, gyro, accel)
        if with_scan:
            frame.scan = self._scan()
            frame.points = self.cloud() if self.cloud_dirs is not None else None
            frame.image = self.render() if self.scenario.sensors.camera is not None else None
        return frame

    def _scan(self) -> np.ndarray:
        lidar = self.scenario.sensors.lidar2d
        d = self.data
        origin = d.site_xpos[self._lidar_site].copy()
        dirs = self._ray_dirs @ d.site_xmat[self._lidar_site].reshape(3, 3).T
        mujoco.mj_multiRay(self.model, d, origin, dirs.ravel(), self._ray_group, 1, -1,
                           self._ray_geom, self._ray_dist, None, lidar.beams, lidar.range_max_m)
        hit = (self._ray_dist >= 0) & (self._ray_dist <= lidar.range_max_m)
        return lidar_ranges(self.scenario.noise, self._ray_dist, hit, lidar.range_min_m, self.rng)

    def cloud(self) -> np.ndarray:
        """(N, 3) [m] 3D LiDAR returns in base_link (no-return rays left out), with range noise and
        dropouts. base_link is the chassis body frame (on the floor between the wheels)."""
        l3 = self.scenario.sensors.lidar3d
        d = self.data
        world_from_base = d.xmat[self._chassis].reshape(3, 3)
        mount = np.asarray(l3.mount_xyz_m)
        origin = d.xpos[self._chassis] + world_from_base @ mount
        n = len(self.cloud_dirs)
        geom, dist = np.zeros(n, np.int32), np.zeros(n, np.float64)
        mujoco.mj_multiRay(self.model, d, origin, (self.cloud_dirs @ world_from_base.T).ravel(),
                           self._ray_group, 1, -1, geom, dist, None, n, l3.range_max_m)
        hit = (dist >= l3.range_min_m) & (dist <= l3.range_max_m)
        r = lidar_ranges(self.scenario.noise, dist, hit, l3.range_min_m, self.rng)
        keep = np.isfinite(r)
        return mount + self.cloud_dirs[keep] * r[keep, None]

    def render(self) -> np.ndarray | None:
        """(H, W, 3) uint8 from the front camera, or None where offscreen GL does not work here
        (`camera_error` then says why, and no further attempt is made)."""
        if self.camera_error is not None:
            return None
        if self._renderer is None:
            cam = self.scenario.sensors.camera
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("error")  # a GL backend's warning (glfw: no DISPLAY) is a failure
                    self._renderer = mujoco.Renderer(self.model, height=cam.height, width=cam.width)
            except (RuntimeError, ImportError, AttributeError, OSError, mujoco.FatalError, Warning) as exc:
                self.camera_error = f"{type(exc).__name__}: {exc}"
                return None
        self._renderer.update_scene(self.data, camera="front")
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def step(self, v_cmd: float, w_cmd: float) -> list[str]:
        """Advance one tick under the (limited) command; returns the names of newly hit geoms."""
        self.drive.limit(v_cmd, w_cmd, DT_S)
        self.drives.command(*self.drive.wheel_speeds())
        touching = self._advance()
        self.tick += 1
        # debounce: a contact that flickers (bounces, grazes) within the window is the same touch
        new = sorted(n for n in touching
                     if self.tick - self._last_touch.get(n, -COLLISION_DEBOUNCE_TICKS - 1) > COLLISION_DEBOUNCE_TICKS)
        self._last_touch.update({n: self.tick for n in touching})
        self.odom = self.wheel_odometry.update(self._encoders(), DT_S).copy()
        self.collisions.extend((self.tick, n) for n in new)
        return new

    def _advance(self) -> set[str]:
        """One tick of physics under the drives' speed references: each substep the motors get the
        drives' torques from the wheels' speeds. Returns the names of the geoms touched
        (_touching) in any substep."""
        d, dt = self.data, self.model.opt.timestep
        touching: set[str] = set()
        for _ in range(self.substeps):
            d.ctrl[:] = self.drives.torque(d.qvel[self._wheel_dofs], dt)
            mujoco.mj_step(self.model, d)
            touching |= self._touching()
        return touching

    def _touching(self) -> set[str]:
        """Names of the geoms (anything but the floor) the robot touches now. Runs every substep:
        the handful of contacts (wheels and casters on the floor, mostly) are read as one list
        and looped over, cheaper at that size than the same in numpy calls."""
        d = self.data
        if not d.ncon:
            return set()
        ours, floor = self._robot_geom, self._floor
        out = set()
        for a, b in d.contact.geom[:d.ncon].tolist():
            if ours[a] != ours[b]:
                other = b if ours[a] else a
                if other != floor:
                    out.add(self.model.geom(other).name or f"geom{other}")
        return out


# The watchdog brakes at this share of robot.max_linear_decel_mps2. Braking the wheels at the full
# limit, the speed loop's overshoot (processes/sim/motor.py) decelerates the robot at (1 + e^-2) of
# the limit as the ramp ends, its speed dipping to -limit x tau / e; any share below 1 / (1 + e^-2)
# = 0.88 keeps the measured deceleration within the limit (tests/integration/test_watchdog.py),
# 0.6 with room for the chassis' pitch on its castor springs.
WATCHDOG_DECEL_SHARE = 0.6
WATCHDOG_LANDING_S = 0.1  # [s] the last ~0.1 m/s decay exponentially: an abrupt end rocks the robot backwards


def watchdog_command(v_applied: float, robot) -> tuple[float, float]:
    """(v, w) that brakes from `v_applied` [m/s] at WATCHDOG_DECEL_SHARE of the deceleration limit,
    easing off near standstill; the turn rate goes to 0 at the angular limit (DiffDrive.limit)."""
    speed = abs(v_applied)
    dv = min(WATCHDOG_DECEL_SHARE * robot.max_linear_decel_mps2, speed / WATCHDOG_LANDING_S) * DT_S
    return (math.copysign(speed - dv, v_applied) if speed - dv > 1e-3 else 0.0), 0.0
