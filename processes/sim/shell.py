"""sim: MuJoCo physics of the robot in its warehouse; owns time.

Subscribes: cmd_vel (TwistStamped, 60 Hz), goal_pose (for display).
Publishes, at tick k (t_k = k/60 s): odom, imu every tick; scan every 6th tick, with points (3D
LiDAR, PointCloud2 in base_link) and camera/image (rgb8) on the same ticks when the scenario fits
them; then clock; then ground_truth/odom (no process waits for it, so it does not delay the
clock); the tick's MCAP writes come after all of them. events on every new contact of the robot
with anything but the floor (one per touch: a geom let go for 0.5 s and touched again is a new
one), and on timeout.
Lockstep: steps to k+1 only once it holds cmd_vel stamped t_k (re-sending tick k's messages when it
waits long, so a lost message never hangs the run). Realtime: paces to the wall clock and applies
the newest cmd_vel; a stale one (> robot.cmd_timeout_s) makes the watchdog brake within the limits.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from zenav.common.protocol import messages
from zenav.common.protocol.clock import DT_S, ns_to_tick, tick_to_ns
from zenav.common.protocol.codec import decode
from zenav.common.errors import CodecError, MessageRejected
from zenav.common.runtime.node import (FUTURE_WINDOW_TICKS, READY_PREFIX, Context, Outbox, mesh_barrier, open_context,
                         stop_on_shutdown_event, wait_for_tokens, write_stats)
from zenav.common.protocol.topics import (CLOCK_HZ, POSE_EVERY_TICKS, PROCESSES, SCAN_PERIOD, SUPERVISOR, TOPICS,
                           published_by)
from zenav.common.geometry import yaw_from_quat
from zenav.common.scenario.params import Scenario
from zenav.processes.sim.noise import BiasedSensor, WheelOdometry, lidar_ranges, odom_variances, pose_noise
from zenav.common.scenario.world import OBSTACLE_GROUP, build_model


# ---- core ---------------------------------------------------------------------------------------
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
        robot_bodies = [m.body(n).id for n in ("chassis", "wheel_left", "wheel_right")]
        self._chassis = m.body("chassis").id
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
        mujoco.mj_forward(m, self.data)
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
        self.data.ctrl[:] = self.drive.wheel_speeds()
        touching: set[str] = set()
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)
            touching |= self._touching()
        self.tick += 1
        # debounce: a contact that flickers (bounces, grazes) within the window is the same touch
        new = sorted(n for n in touching
                     if self.tick - self._last_touch.get(n, -COLLISION_DEBOUNCE_TICKS - 1) > COLLISION_DEBOUNCE_TICKS)
        self._last_touch.update({n: self.tick for n in touching})
        self.odom = self.wheel_odometry.update(self._encoders(), DT_S).copy()
        self.collisions.extend((self.tick, n) for n in new)
        return new

    def _touching(self) -> set[str]:
        """Names of the geoms (anything but the floor) the robot touches now. Runs every substep:
        the handful of contacts (wheels and casters on the floor, mostly) are read as one list
        and looped over, ~4 us against ~15 for the same in numpy calls."""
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


# ---- shell --------------------------------------------------------------------------------------
RESEND_AFTER_S = 0.5  # [s] wall: re-send tick k when cmd_vel k has not come back by then
LOCKSTEP_TIMEOUT_S = 10.0  # [s] wall: then the watchdog brakes and the sim moves on
# The watchdog brakes at this share of robot.max_linear_decel_mps2. Braking the wheels at the full
# limit, the chassis pitches about the axle onto its front caster and the soft wheel contacts creep:
# ground truth (base_link) then decelerates at 1.5-1.7x the wheels' rate for ~0.1 s (commanded
# 2.0 m/s^2: 3.0 m/s^2 over 83 ms; commanded 1.2: 2.0), so 0.6 keeps the robot's measured
# deceleration within the limit (tests/integration/test_watchdog.py).
WATCHDOG_DECEL_SHARE = 0.6
WATCHDOG_LANDING_S = 0.1  # [s] the last ~0.1 m/s decay exponentially: an abrupt end rocks the robot backwards


def watchdog_command(v_applied: float, robot) -> tuple[float, float]:
    """(v, w) that brakes from `v_applied` [m/s] at WATCHDOG_DECEL_SHARE of the deceleration limit,
    easing off near standstill; the turn rate goes to 0 at the angular limit (DiffDrive.limit)."""
    speed = abs(v_applied)
    dv = min(WATCHDOG_DECEL_SHARE * robot.max_linear_decel_mps2, speed / WATCHDOG_LANDING_S) * DT_S
    return (math.copysign(speed - dv, v_applied) if speed - dv > 1e-3 else 0.0), 0.0


class CommandInbox:
    """cmd_vel by tick (lockstep) and the newest one (realtime); fed by the zenoh callback. The
    same checks as every process's inbox: decodable, finite, not stale, not from the future, the
    first valid one per tick wins."""

    def __init__(self, drops):
        self.drops = drops
        self.cv = threading.Condition()
        self.by_tick: dict[int, tuple[float, float]] = {}
        self.latest: tuple[int, float, float] | None = None
        self.current_tick = 0  # the tick the sim is at (set by its loop)

    def on_payload(self, raw: bytes) -> None:
        msgtype = TOPICS["cmd_vel"].msgtype
        try:
            msg = decode(raw, msgtype)
            tick = ns_to_tick(messages.stamp_ns(msg))
            bad = messages.non_finite_field(msg, msgtype)
            v, w = messages.twist_vw(msg)
        except (CodecError, MessageRejected, AttributeError, TypeError) as exc:
            self.drops.drop("cmd_vel", str(exc))
            return
        if bad:
            self.drops.drop("cmd_vel", f"non-finite {bad}")
            return
        with self.cv:
            if tick < self.current_tick:
                return  # a re-send of a tick already stepped: the protocol's, not bad input
            if tick > self.current_tick + FUTURE_WINDOW_TICKS:
                self.drops.drop("cmd_vel", f"stamp of tick {tick} is from the future (at {self.current_tick})")
                return
            self.by_tick.setdefault(tick, (v, w))
            if self.latest is None or tick >= self.latest[0]:
                self.latest = (tick, v, w)
            self.cv.notify_all()

    def wait(self, tick: int, timeout_s: float) -> tuple[float, float] | None:
        with self.cv:
            self.current_tick = tick
            if not self.cv.wait_for(lambda: tick in self.by_tick, timeout_s):
                return None
            cmd = self.by_tick[tick]
            for k in [k for k in self.by_tick if k <= tick]:
                del self.by_tick[k]
            return cmd


def _log_world(rerun, core: SimCore) -> None:
    from zenav.common.scenario.world import solids

    sol = solids(core.scenario)
    rerun.world_frame()
    rerun.boxes("world/obstacles", [s.center for s in sol], [s.half for s in sol], [s.yaw for s in sol],
                colors=[[int(255 * c) for c in s.rgba] for s in sol], labels=[s.name for s in sol],
                static=True)
    r = core.scenario.robot
    rerun.boxes("world/robot/body", [[0, 0, r.height_m / 2]],
                [[r.length_m / 2, r.width_m / 2, r.height_m / 2]], colors=[[230, 140, 25]], static=True)


def _log_tick(rerun, core: SimCore, frame: Frame) -> None:
    x, y, yaw = frame.ground_truth[:3]
    if frame.tick % POSE_EVERY_TICKS == 0:
        rerun.pose("world/robot", x, y, yaw)
    if frame.scan is not None:
        hit = np.isfinite(frame.scan)
        a = core.scan_angles[hit] + yaw
        r = frame.scan[hit]
        mx, my, mz = core.scenario.sensors.lidar2d.mount_xyz_m
        ox, oy = x + mx * math.cos(yaw) - my * math.sin(yaw), y + mx * math.sin(yaw) + my * math.cos(yaw)
        pts = np.column_stack((ox + r * np.cos(a), oy + r * np.sin(a), np.full(len(r), mz)))
        rerun.points("world/scan", pts, radii=0.03, colors=[255, 40, 40])


def publish_frame(outbox: Outbox, core: SimCore, frame: Frame) -> None:
    """Sensors due at the frame's tick, then clock (the tick protocol's last word), then ground
    truth (no process waits for it: the supervisor watches it) and the MCAP writes: what the
    processes wait for goes out first."""
    ns = tick_to_ns(frame.tick)
    noise = core.scenario.noise
    outbox.new_tick()
    outbox.publish("odom", messages.odometry(ns, *frame.odom, pose_cov=core.odom_cov[0],
                                             twist_cov=core.odom_cov[1]), ns, defer=True)
    outbox.publish("imu", messages.imu(ns, frame.gyro, frame.accel, noise.gyro_sigma_radps**2,
                                       noise.accel_sigma_mps2**2), ns, defer=True)
    if frame.scan is not None:
        lidar = core.scenario.sensors.lidar2d
        outbox.publish("scan", messages.laser_scan(
            ns, core.scan_angles[0], core.scan_angles[1] - core.scan_angles[0], lidar.range_min_m,
            lidar.range_max_m, frame.scan, scan_time=SCAN_PERIOD * DT_S), ns, defer=True)
    if frame.points is not None:
        outbox.publish("points", messages.point_cloud(ns, frame.points), ns, defer=True)
    if frame.image is not None:
        outbox.publish("camera/image", _image(ns, frame.image), ns, defer=True)
    outbox.publish("clock", messages.clock(ns), ns, defer=True)
    outbox.publish("ground_truth/odom", messages.odometry(ns, *frame.ground_truth), ns, defer=True)
    outbox.record()


def _image(ns: int, rgb: np.ndarray):
    """sensor_msgs/Image, rgb8, of an (H, W, 3) uint8 render from the front camera."""
    from zenav.common.protocol.codec import TYPES

    h, w = rgb.shape[:2]
    return TYPES["sensor_msgs/msg/Image"](header=messages.header(ns, "front_camera"), height=h, width=w,
                                          encoding="rgb8", is_bigendian=0, step=3 * w,
                                          data=np.ascontiguousarray(rgb, dtype=np.uint8).ravel())


def main(argv=None) -> int:
    sys.setswitchinterval(5e-4)
    ctx, mcap, stop = open_context("sim", __doc__, argv)
    try:
        return _run(ctx, mcap, stop)
    finally:
        mcap.close()
        ctx.rerun.close()
        ctx.bus.close()


def _run(ctx: Context, mcap, stop: threading.Event) -> int:
    sc = ctx.scenario
    core = SimCore(sc, np.random.default_rng(sc.seed))
    if isinstance(ctx.args.out, Path) and not ctx.args.no_record:
        (ctx.args.out / "world.xml").write_text(core.mjcf)
    outbox = Outbox(ctx.bus, [t.name for t in published_by("sim")], mcap)
    commands = CommandInbox(ctx.drops)
    ctx.bus.subscribe("cmd_vel", commands.on_payload)
    goal_seen = threading.Event()

    def on_goal(raw: bytes) -> None:
        try:
            goal = messages.pose_xyyaw(decode(raw, TOPICS["goal_pose"].msgtype).pose)
        except (CodecError, MessageRejected, AttributeError) as exc:
            ctx.drops.drop("goal_pose", str(exc))
            return
        ctx.log.info("goal (%.2f, %.2f, %.2f)", *goal)
        goal_seen.set()

    ctx.bus.subscribe("goal_pose", on_goal)
    stop_on_shutdown_event(ctx.bus, stop, ctx.log)
    _log_world(ctx.rerun, core)
    if not mesh_barrier(ctx.bus, "sim", stop, 30.0, ctx.log) or not _wait_ready(ctx, goal_seen, stop):
        return 1
    ctx.log.info("all processes ready; %s in %s mode", sc.name, "realtime" if ctx.args.realtime else "lockstep")
    if sc.sensors.camera is not None and core.render() is None:
        ctx.log.warning("camera fitted but no offscreen GL here (%s; MUJOCO_GL=egl or osmesa "
                        "may work): no camera/image this run", core.camera_error)
    limit_ticks = int(round(sc.time_limit_s * CLOCK_HZ))
    wall0 = None
    stale = 0
    latencies: list[float] = []
    behind: list[float] = []  # realtime: [s] each clock went out after its slot on the schedule
    while not stop.is_set() and core.tick <= limit_ticks:
        k = core.tick
        frame = core.sense(with_scan=TOPICS["scan"].due(k))
        publish_frame(outbox, core, frame)
        clock_sent = time.perf_counter()
        if wall0 is None:
            # the schedule starts when the first clock is out (its first puts take ~20 ms)
            wall0 = time.monotonic() - k * DT_S
        elif ctx.args.realtime:
            behind.append(time.monotonic() - (wall0 + k * DT_S))
        ctx.rerun.set_tick(k)
        _log_tick(ctx.rerun, core, frame)
        cmd = _command_for(ctx, commands, outbox, k, wall0, stop)
        latencies.append(time.perf_counter() - clock_sent)
        if cmd is None:
            stale += 1
            cmd = watchdog_command(core.drive.v, sc.robot)  # brake within the deceleration limit
        for body in core.step(*cmd):
            ctx.log.warning("collision with %s at t=%.2f s", body, core.tick * DT_S)
            outbox.publish("events", messages.event("collision", tick_to_ns(core.tick), "sim",
                                                    body=body), tick_to_ns(core.tick))
    if core.tick > limit_ticks:
        outbox.publish("events", messages.event("timeout", tick_to_ns(core.tick), "sim",
                                                limit_s=sc.time_limit_s), tick_to_ns(core.tick))
        stop.wait()
    if latencies:
        # tick latency: clock k sent -> cmd_vel k held, wall time (what issue #9's target is about)
        lat_ms = np.array(latencies) * 1e3
        ctx.stats["tick_latency_ms"] = _percentiles(lat_ms, (50, 90, 99))
        ctx.stats["loop_wall_s"] = round(time.monotonic() - wall0, 3)
    if behind:
        # realtime: how far behind the 60 Hz schedule each clock went out, by the sim's own clock
        # (a bystander on the bus adds its own delays); late = more than one period behind
        b_ms = np.maximum(np.array(behind), 0.0) * 1e3
        ctx.stats["behind_schedule_ms"] = _percentiles(b_ms, (50, 99))
        ctx.stats["late_ticks"] = int((b_ms > DT_S * 1e3).sum())
    ctx.stats.update(ticks=core.tick, stale_commands=stale, collisions=core.collisions)
    write_stats(ctx, outbox.published)
    return 0


def _percentiles(ms: np.ndarray, ps: tuple[int, ...]) -> dict:
    """{"p50": .., .., "max": ..} of ms, to the microsecond."""
    values = np.percentile(ms, [*ps, 100]).round(3).tolist()
    return dict(zip([f"p{p}" for p in ps] + ["max"], values))


def _wait_ready(ctx: Context, goal_seen: threading.Event, stop: threading.Event) -> bool:
    """Start ticking once every process has passed its mesh barrier and the goal is out."""
    return wait_for_tokens(ctx.bus, READY_PREFIX, set(PROCESSES) | {SUPERVISOR}, stop, 30.0, ctx.log,
                           "not ready", also=goal_seen.is_set, also_missing="no goal_pose")


def _command_for(ctx, commands: CommandInbox, outbox: Outbox, k: int, wall0: float, stop):
    if ctx.args.realtime:
        commands.current_tick = max(0, k - int(ctx.scenario.robot.cmd_timeout_s * CLOCK_HZ))
        delay = wall0 + (k + 1) * DT_S - time.monotonic()
        if delay > 0:
            stop.wait(delay)
        latest = commands.latest
        if latest is None or (k - latest[0]) * DT_S > ctx.scenario.robot.cmd_timeout_s:
            return None
        return latest[1], latest[2]
    waited = 0.0
    while not stop.is_set() and waited < LOCKSTEP_TIMEOUT_S:
        cmd = commands.wait(k, RESEND_AFTER_S)
        if cmd is not None:
            return cmd
        waited += RESEND_AFTER_S
        outbox.resend()
    if not stop.is_set():
        ctx.log.warning("no cmd_vel for tick %d after %.0f s: watchdog brakes", k, waited)
    return None

