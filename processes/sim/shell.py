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

import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zenav.common.errors import CodecError, MessageRejected
from zenav.common.geometry import lidar_pose
from zenav.common.protocol import messages
from zenav.common.protocol.clock import DT_S, tick_to_ns
from zenav.common.protocol.codec import TYPES, decode
from zenav.common.protocol.topics import (CLOCK_HZ, PROCESSES, SCAN_PERIOD, SUPERVISOR, TOPICS, inputs_of,
                                          live_log_due, pose_log_due, published_by)
from zenav.common.runtime.barrier import READY_PREFIX, mesh_barrier, wait_for_tokens
from zenav.common.runtime.inbox import Inbox
from zenav.common.runtime.loop import Context, open_context, write_stats
from zenav.common.runtime.outbox import Outbox
from zenav.common.runtime.signals import stop_on_shutdown_event
from zenav.common.scenario.world import solids
from zenav.processes.sim.core import Frame, SimCore, watchdog_command


RESEND_AFTER_S = 0.5  # [s] wall: re-send tick k when cmd_vel k has not come back by then
LOCKSTEP_TIMEOUT_S = 10.0  # [s] wall: then the watchdog brakes and the sim moves on


def _log_world(rerun, core: SimCore) -> None:
    sol = solids(core.scenario)
    rerun.world_frame()
    rerun.boxes("world/obstacles", [s.center for s in sol], [s.half for s in sol], [s.yaw for s in sol],
                colors=[[int(255 * c) for c in s.rgba] for s in sol], labels=[s.name for s in sol],
                static=True)
    r = core.scenario.robot
    rerun.boxes("world/robot/body", [[0, 0, r.height_m / 2]],
                [[r.length_m / 2, r.width_m / 2, r.height_m / 2]], colors=[[230, 140, 25]], static=True)
    # the footprint's heading, drawn on top so the top-down view shows which way the robot faces
    rerun.arrow("world/robot/heading", [0, 0, r.height_m + 0.01], [r.length_m / 2 + 0.15, 0, 0],
                (255, 255, 255), static=True)


def _log_tick(rerun, core: SimCore, frame: Frame) -> None:
    x, y, yaw = frame.ground_truth[:3]
    if pose_log_due(frame.tick):
        rerun.pose("world/robot", x, y, yaw)
    if live_log_due(frame.tick):
        rerun.trail("ground_truth", x, y, radius=0.05)
    if frame.scan is not None:
        hit = np.isfinite(frame.scan)
        a = core.scan_angles[hit] + yaw
        r = frame.scan[hit]
        mount = core.scenario.sensors.lidar2d.mount_xyz_m
        ox, oy, _ = lidar_pose((x, y, yaw), mount)
        mz = mount[2]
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
    commands = Inbox("sim", inputs_of("sim"), ctx.args.realtime, ctx.drops)
    commands.start_at(0)
    ctx.bus.subscribe("cmd_vel", commands.callback("cmd_vel"), inline=True)
    goal_seen = _subscribe_goal(ctx)
    stop_on_shutdown_event(ctx.bus, stop, ctx.log)
    _log_world(ctx.rerun, core)
    if not mesh_barrier(ctx.bus, "sim", stop, 30.0, ctx.log) or not _wait_ready(ctx, goal_seen, stop):
        return 1
    ctx.log.info("all processes ready; %s in %s mode", sc.name, "realtime" if ctx.args.realtime else "lockstep")
    if sc.sensors.camera is not None and core.render() is None:
        ctx.log.warning("camera fitted but no offscreen GL here (%s; MUJOCO_GL=egl or osmesa "
                        "may work): no camera/image this run", core.camera_error)
    limit_ticks = int(round(sc.time_limit_s * CLOCK_HZ))
    timing = _tick_loop(ctx, core, outbox, commands, stop, limit_ticks)
    if core.tick > limit_ticks:
        outbox.publish("events", messages.event("timeout", tick_to_ns(core.tick), "sim",
                                                limit_s=sc.time_limit_s), tick_to_ns(core.tick))
        stop.wait()
    _timing_stats(ctx, timing)
    ctx.stats.update(ticks=core.tick, stale_commands=timing.stale, collisions=core.collisions)
    write_stats(ctx, outbox.published)
    return 0


def _subscribe_goal(ctx: Context) -> threading.Event:
    """Subscribe to goal_pose, logging each goal; the event is set once one has come."""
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
    return goal_seen


@dataclass
class _Timing:
    """What the tick loop measures on the wall clock, for the stats."""

    wall0: float | None = None  # [s] monotonic: when tick 0 was due on the schedule
    stale: int = 0  # ticks stepped under the watchdog's command
    latencies: list[float] = field(default_factory=list)  # [s] clock k sent -> cmd_vel k held
    behind: list[float] = field(default_factory=list)  # realtime: [s] each clock went out after its slot


def _tick_loop(ctx: Context, core: SimCore, outbox: Outbox, commands: Inbox, stop: threading.Event,
               limit_ticks: int) -> _Timing:
    """Sense, publish, log and step each tick up to `limit_ticks` (or a stop)."""
    timing = _Timing()
    while not stop.is_set() and core.tick <= limit_ticks:
        k = core.tick
        frame = core.sense(with_scan=TOPICS["scan"].due(k))
        publish_frame(outbox, core, frame)
        clock_sent = time.perf_counter()
        if timing.wall0 is None:
            # the schedule starts when the first clock is out (its first puts are slow)
            timing.wall0 = time.monotonic() - k * DT_S
        elif ctx.args.realtime:
            timing.behind.append(time.monotonic() - (timing.wall0 + k * DT_S))
        ctx.rerun.set_tick(k)
        _log_tick(ctx.rerun, core, frame)
        cmd = _command_for(ctx, commands, outbox, k, timing.wall0, stop)
        timing.latencies.append(time.perf_counter() - clock_sent)
        if cmd is None:
            timing.stale += 1
            cmd = watchdog_command(core.drive.v, ctx.scenario.robot)  # brake within the deceleration limit
        _step(ctx, core, outbox, cmd)
    return timing


def _step(ctx: Context, core: SimCore, outbox: Outbox, cmd: tuple[float, float]) -> None:
    """Step the physics one tick under `cmd`; an event for each new collision."""
    for body in core.step(*cmd):
        ctx.log.warning("collision with %s at t=%.2f s", body, core.tick * DT_S)
        outbox.publish("events", messages.event("collision", tick_to_ns(core.tick), "sim",
                                                body=body), tick_to_ns(core.tick))


def _timing_stats(ctx: Context, timing: _Timing) -> None:
    if timing.latencies:
        # tick latency: clock k sent -> cmd_vel k held, wall time
        lat_ms = np.array(timing.latencies) * 1e3
        ctx.stats["tick_latency_ms"] = _percentiles(lat_ms, (50, 90, 99))
        # by the tick's place in the map period (0: scan ticks, the mapper's and the controller's
        # collision guard; 3: the planner's): which part of the schedule the slow ticks are
        phase = np.arange(len(lat_ms)) % SCAN_PERIOD
        ctx.stats["tick_latency_by_phase_ms"] = {
            str(p): _percentiles(lat_ms[phase == p], (50, 99)) for p in range(SCAN_PERIOD) if np.any(phase == p)}
        ctx.stats["loop_wall_s"] = round(time.monotonic() - timing.wall0, 3)
    if timing.behind:
        # realtime: how far behind the 60 Hz schedule each clock went out, by the sim's own clock
        # (a bystander on the bus adds its own delays); late = more than one period behind
        b_ms = np.maximum(np.array(timing.behind), 0.0) * 1e3
        ctx.stats["behind_schedule_ms"] = _percentiles(b_ms, (50, 99))
        ctx.stats["late_ticks"] = int((b_ms > DT_S * 1e3).sum())


def _percentiles(ms: np.ndarray, ps: tuple[int, ...]) -> dict:
    """{"p50": .., .., "max": ..} of ms, to the microsecond."""
    values = np.percentile(ms, [*ps, 100]).round(3).tolist()
    return dict(zip([f"p{p}" for p in ps] + ["max"], values))


def _wait_ready(ctx: Context, goal_seen: threading.Event, stop: threading.Event) -> bool:
    """Start ticking once every process has passed its mesh barrier and the goal is out."""
    return wait_for_tokens(ctx.bus, READY_PREFIX, set(PROCESSES) | {SUPERVISOR}, stop, 30.0, ctx.log,
                           "not ready", also=goal_seen.is_set, also_missing="no goal_pose")


def _command_for(ctx, commands: Inbox, outbox: Outbox, k: int, wall0: float, stop):
    """(v, w) to execute from tick k: lockstep, cmd_vel stamped k (re-sending the tick while it
    is missing); realtime, the newest one unless older than the command timeout. None: brake."""
    if ctx.args.realtime:
        commands.at_tick(k)
        delay = wall0 + (k + 1) * DT_S - time.monotonic()
        if delay > 0:
            stop.wait(delay)
        latest = commands.newest("cmd_vel")
        if latest is None or (k - latest[0]) * DT_S > ctx.scenario.robot.cmd_timeout_s:
            return None
        return messages.twist_vw(latest[1])
    waited = 0.0
    while not stop.is_set() and waited < LOCKSTEP_TIMEOUT_S:
        inputs = commands.take(k, RESEND_AFTER_S)
        if inputs is not None:
            return messages.twist_vw(inputs["cmd_vel"])
        waited += RESEND_AFTER_S
        outbox.resend()
    if not stop.is_set():
        ctx.log.warning("no cmd_vel for tick %d after %.0f s: watchdog brakes", k, waited)
    return None

