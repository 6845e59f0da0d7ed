"""bench (`zenav bench`): how fast the pipeline runs on this machine, and where its time goes.

    zenav bench [--out FILE] [--quick] [--repeats N] [--pipeline-repeats N] [--realtime-soak S]
                [--time-limit-s S] [--profile [--py-spy PATH] [--profile-s S]]

Measures, each on this machine, and prints a table and writes JSON (default bench.json):
- pipeline: `zenav run` on `default` in lockstep, recording and with --no-record. Two real-time
  factors: `summary_rtf` (summary.json: sim time over the supervisor's whole wall time, start-up and
  the summary included) and `steady_rtf` (a bench-side observer on the run's bus: ticks between the
  first and the last `clock` it hears, over the wall time between them);
- tick latency: the observer's monotonic time from hearing `clock` k to hearing `cmd_vel` k (both
  one loopback hop from their publishers, so the hop cancels to first order);
- per process: CPU seconds per sim second (from /proc/<pid>/stat, sampled every 0.2 s, between the
  first and last clock) and peak memory (VmHWM);
- the sim alone: SimCore.sense + step + encode + put on a real zenoh session, lockstep with a
  second process that answers each clock with a cmd_vel (the ceiling), and without the bus;
- zenoh hop latency between two processes on loopback, raw bytes (64 B, 1500 B) and through the
  codec (a TwistStamped and a LaserScan, encode + put + deliver + decode), one-way on the shared
  CLOCK_MONOTONIC;
- per-operation costs of the pure cores, in CPU time of the calling thread (robust to a loaded
  machine): EKF step, controller step, mapper update vs map size and beam count, occupancy +
  costmap, inflation, OMPL solve on `default`. (mapper_update_cost, the mapper's own, times wall.)
- each process's own work (`work`): the first recorded pipeline run's inputs fed to each downstream
  process's shell through its real inbox callbacks, one process at a time, no bus (process_work_ms),
  against the CPU the pipeline spent per sim tick: what the robotics costs, and what the rest is.
Cheap figures are repeated (--repeats), pipeline runs too (--pipeline-repeats, default 3), and
reported as min/median/max over repeats. With --profile,
one more recorded pipeline run is sampled by py-spy per process during the ticking phase; the
top self/inclusive costs per process go into the JSON (`profile`) and the raw collapsed stacks
(flamegraph.pl input) into <out>.pyspy/.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import shutil
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from zenav.common.protocol import messages
from zenav.common.protocol.clock import CLOCK_HZ, DT_S, ns_to_tick, tick_to_ns
from zenav.common.protocol.codec import decode, encode
from zenav.common.errors import BusError, CodecError, MessageRejected
from zenav.common.protocol.topics import TOPICS

REPO = Path(__file__).resolve().parents[1]
TARGET_RTF = 20.0
TARGET_SHARE = 0.5
TARGET_TICK_P99_MS = 5.0
TARGET_MAP_GROWTH = 2.0
HOP_NAMESPACES = {"raw_64B": 64, "raw_1500B": 1500, "codec_twist": None, "codec_scan": None}
CEILING_NS = "ceiling"
# leaf frames of a blocked thread (Thread.run's leaf is zenoh's native channel receive)
WAIT_FRAMES = ("Condition.wait (", "Event.wait (", "Thread.run (", "sleep (", "Thread._wait_for_tstate_lock (")
SIM_TOPICS = ("ground_truth/odom", "odom", "imu", "scan", "clock")


# ---- statistics -----------------------------------------------------------------------------------
def dist(samples) -> dict:
    """{n, min, p50, p99, max, mean} of a sample list (NaN-free); empty -> n=0 and Nones."""
    a = np.asarray(list(samples), dtype=float)
    if a.size == 0:
        return {"n": 0, "min": None, "p50": None, "p99": None, "max": None, "mean": None}
    return {"n": int(a.size), "min": float(a.min()), "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max()), "mean": float(a.mean())}


def spread(values) -> dict:
    """min/median/max over repeats of one figure (Nones dropped)."""
    v = [float(x) for x in values if x is not None]
    if not v:
        return {"min": None, "median": None, "max": None, "values": []}
    return {"min": min(v), "median": statistics.median(v), "max": max(v), "values": v}


def repeated(fn, repeats: int) -> dict:
    """Call fn() `repeats` times (each returns a flat {name: number}); spread of each name."""
    runs = [fn() for _ in range(repeats)]
    return {k: spread([r[k] for r in runs]) for k in runs[0]}


# The cores' costs are CPU time of the calling thread, not wall time: on a shared 2-core machine a
# CPU-bound loop is preempted for whole time slices, which wall time would count as its cost.
cpu_clock = time.thread_time


def time_calls(fn, n: int, warmup: int = 3) -> list[float]:
    """CPU seconds (this thread) of each of n calls of fn() (after `warmup` untimed ones)."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(n):
        t0 = cpu_clock()
        fn()
        out.append(cpu_clock() - t0)
    return out


# ---- per-operation costs of the pure cores --------------------------------------------------------
def ekf_step_us(n: int = 2000) -> dict:
    from zenav.common.scenario.params import load
    from zenav.processes.estimator.shell import EstimatorCore

    sc = load("default")
    core = EstimatorCore(sc.ekf, sc.start_pose)
    rng = np.random.default_rng(0)
    odoms = rng.normal(0, 0.01, (n + 3, 5)) + [1.5, 1.5, 0.0, 0.5, 0.1]
    it = iter(range(n + 3))

    def step():
        i = next(it)
        core.step(odoms[i], 0.1, (0.5, 0.1))

    d = dist(1e6 * np.array(time_calls(step, n)))
    return {"p50": d["p50"], "p99": d["p99"]}


def controller_step_us(n: int = 2000) -> dict:
    from zenav.common.scenario.params import load
    from zenav.processes.controller.shell import ControllerCore

    sc = load("default")
    core = ControllerCore(sc.controller, sc.robot)
    xs = np.linspace(1.5, 12.0, 400)
    plan = np.column_stack((xs, 1.5 + np.sin(xs / 2), np.zeros_like(xs)))
    goal = (12.0, 1.5 + math.sin(6.0), 0.0)
    poses = [(1.5 + 0.01 * i, 1.5 + math.sin((1.5 + 0.01 * i) / 2), 0.3) for i in range(n + 3)]
    it = iter(poses)
    d = dist(1e6 * np.array(time_calls(lambda: core.step(next(it), plan, goal), n)))
    return {"p50": d["p50"], "p99": d["p99"]}


def _synthetic_scan(beams: int, fov_deg: float, range_max_m: float, rng) -> tuple[np.ndarray, np.ndarray]:
    half = math.radians(fov_deg) / 2
    angles = np.linspace(-half, half, beams)
    ranges = rng.uniform(0.5, 10.0, beams)
    ranges[rng.random(beams) < 0.15] = np.inf  # no return
    return angles, ranges


def _mapper_direct_ms(size_m: float, beams: int, scans: int) -> float:
    """Fallback when processes.mapper has no mapper_update_cost: median [ms] of update +
    occupancy() + costmap() on a size_m square map at the default resolution, synthetic scans."""
    from zenav.common.grid import GridSpec
    from zenav.common.scenario.params import load
    from zenav.processes.mapper.shell import MapperCore

    sc = load("default")
    lidar = sc.sensors.lidar2d
    rng = np.random.default_rng(1)
    core = MapperCore(sc.mapper, GridSpec.covering((size_m, size_m), sc.mapper.resolution_m),
                      sc.robot.inscribed_radius_m)
    angles, ranges = _synthetic_scan(beams, lidar.fov_deg, lidar.range_max_m, rng)
    pose = [size_m / 2, size_m / 2, 0.0]

    def one():
        pose[2] += 0.1
        core.update(tuple(pose), angles, ranges, lidar.range_max_m)
        core.occupancy()
        core.costmap()

    return 1e3 * float(np.median(time_calls(one, scans)))


def default_scans(n_scans: int = 10):
    """(world_from_lidar, angles, ranges) of real SimCore scans on `default` (driving a curve)."""
    from zenav.common.scenario.params import load
    from zenav.processes.mapper.shell import lidar_pose
    from zenav.processes.sim.shell import SimCore

    sc = load("default")
    core = SimCore(sc, np.random.default_rng(sc.seed))
    out = []
    while len(out) < n_scans:
        frame = core.sense(with_scan=TOPICS["scan"].due(core.tick))
        if frame.scan is not None:
            out.append((lidar_pose(tuple(frame.ground_truth[:3]), sc.sensors.lidar2d.mount_xyz_m),
                        core.scan_angles, frame.scan))
        core.step(0.6, 0.15)
    return sc, out


def mapper_default_ms(n_scans: int = 10) -> dict:
    """The mapper's work per scan on `default` with real scans: core (update + occupancy + costmap)
    and the shell's messages (two OccupancyGrid built and encoded)."""
    from zenav.common.grid import GridSpec
    from zenav.processes.mapper.shell import MapperCore

    sc, scans = default_scans(n_scans)
    grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
    core = MapperCore(sc.mapper, grid, sc.robot.inscribed_radius_m)
    t_core, t_msg = [], []
    for pose, angles, ranges in scans:
        t0 = cpu_clock()
        core.update(pose, angles, ranges, sc.sensors.lidar2d.range_max_m)
        occ, cost = core.occupancy(), core.costmap()
        t1 = cpu_clock()
        for grid_values in (occ, cost):
            encode(messages.occupancy_grid(0, grid.resolution_m, grid.origin_xy, grid_values),
                   TOPICS["map"].msgtype)
        t_msg.append(cpu_clock() - t1)
        t_core.append(t1 - t0)
    return {"core_p50": 1e3 * float(np.median(t_core)), "core_max": 1e3 * float(np.max(t_core)),
            "messages_p50": 1e3 * float(np.median(t_msg)), "cells": float(grid.width * grid.height)}


def mapper_growth_ms(map_sizes_m=(40, 80, 120, 200), beam_counts=(135, 271, 541, 1081), scans: int = 20) -> dict:
    """Per-scan cost [ms] by square map size (default beams) and by beam count (smallest map), from
    processes.mapper.mapper_update_cost(map_size_m, beams) when it exists, else measured directly;
    plus map_publish_cost (one map message built and encoded) by size when that exists."""
    from zenav.processes.mapper import shell as mp

    cost_fn = getattr(mp, "mapper_update_cost", None)

    def per(size_m, beams):
        if callable(cost_fn):
            return float(cost_fn(size_m, beams, scans=scans))
        return _mapper_direct_ms(size_m, beams, scans)

    out: dict[str, float] = {}
    for s in map_sizes_m:
        out[f"per_scan_{s}m"] = per(s, 271)
    for b in beam_counts:
        out[f"per_scan_{b}beams"] = per(map_sizes_m[0], b)
    lo, hi = map_sizes_m[0], map_sizes_m[-1]
    out["growth_area_x%d" % round((hi / lo) ** 2)] = out[f"per_scan_{hi}m"] / out[f"per_scan_{lo}m"]
    out["growth_beams_x%d" % round(beam_counts[-1] / beam_counts[0])] = (
        out[f"per_scan_{beam_counts[-1]}beams"] / out[f"per_scan_{beam_counts[0]}beams"])
    publish_fn = getattr(mp, "map_publish_cost", None)
    if callable(publish_fn):
        for s in map_sizes_m:
            out[f"map_message_{s}m"] = float(np.median([publish_fn(s) for _ in range(3)]))
    return out


def mapper_method() -> str:
    from zenav.processes.mapper import shell as mp

    if callable(getattr(mp, "mapper_update_cost", None)):
        return "zenav.processes.mapper.mapper_update_cost (update with in-place map and costmap)"
    return "bench: MapperCore.update + occupancy() + costmap(), synthetic scans"


def _ground_truth_costmap():
    from zenav.common.grid import GridSpec
    from zenav.common.scenario.params import load
    from zenav.common.scenario.world import ground_truth_grid
    from zenav.processes.mapper.shell import inflate

    sc = load("default")
    res = sc.mapper.resolution_m
    lethal = ground_truth_grid(sc, res, (0.0, sc.robot.height_m))
    grid = GridSpec(res, (0.0, 0.0), lethal.shape[1], lethal.shape[0])

    def costmap():
        return inflate(lethal, res, sc.robot.inscribed_radius_m, sc.mapper.inflation_radius_m,
                       sc.mapper.cost_scaling)

    return sc, grid, lethal, costmap


def inflation_ms(n: int = 20) -> dict:
    _, _, lethal, costmap = _ground_truth_costmap()
    d = dist(1e3 * np.array(time_calls(costmap, n)))
    return {"p50": d["p50"], "p99": d["p99"], "cells": float(lethal.size)}


def ompl_solve_ms(n: int = 20) -> dict:
    """The planner's solve from start to goal of `default` on the inflated ground-truth costmap,
    n plans (processes.planner.plan_path, whichever of its two signatures is present)."""
    import inspect

    from zenav.processes.planner import shell as pl

    sc, grid, _, costmap = _ground_truth_costmap()
    cost = costmap()
    start, goal = sc.start_pose, sc.goal_poses[0]
    extra = {}
    if "fp" in inspect.signature(pl.plan_path).parameters:  # footprint-based planner
        core = pl.PlannerCore(sc.planner, sc.robot, sc.seed)
        t0 = cpu_clock()
        fp = core.footprint(cost, grid)
        extra["footprint_ms"] = 1e3 * (cpu_clock() - t0)

        def solve():
            return pl.plan_path(fp, start, goal, sc.planner)[0]
    else:
        threshold = pl.PlannerCore(sc.planner, sc.robot, sc.mapper, sc.seed).threshold

        def solve():
            return pl.plan_path(cost, grid, start, goal, threshold, sc.planner)
    times, failed = [], 0
    for _ in range(n):
        t0 = cpu_clock()
        path = solve()
        times.append(cpu_clock() - t0)
        failed += path is None
    d = dist(1e3 * np.array(times))
    return {"p50": d["p50"], "p99": d["p99"], "max": d["max"], "failed": float(failed), **extra}


def codec_us(n: int = 500) -> dict:
    """encode / decode of the messages a tick carries, and of the 10 Hz grid."""
    from zenav.common.scenario.params import load
    from zenav.common.grid import GridSpec

    sc = load("default")
    lidar = sc.sensors.lidar2d
    angles, ranges = _synthetic_scan(lidar.beams, lidar.fov_deg, lidar.range_max_m, np.random.default_rng(2))
    grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
    ns = tick_to_ns(123)
    msgs = {
        "clock": messages.clock(ns),
        "odom": messages.odometry(ns, 1.0, 2.0, 0.3, 0.5, 0.1, pose_cov=[1e-4] * 6, twist_cov=[1e-3] * 6),
        "imu": messages.imu(ns, [0, 0, 0.1], [0.1, 0, 9.81], 1e-6, 1e-4),
        "scan": messages.laser_scan(ns, angles[0], angles[1] - angles[0], lidar.range_min_m, lidar.range_max_m,
                                    ranges),
        "cmd_vel": messages.twist_stamped(ns, 0.5, 0.1),
        "costmap": messages.occupancy_grid(ns, grid.resolution_m, grid.origin_xy,
                                           np.zeros(grid.shape, np.int8)),
    }
    out = {}
    for name, msg in msgs.items():
        msgtype = TOPICS[name].msgtype
        raw = encode(msg, msgtype)
        k = n if name != "costmap" else max(20, n // 10)
        out[f"{name}_bytes"] = float(len(raw))
        out[f"{name}_encode_us"] = 1e6 * float(np.median(time_calls(lambda: encode(msg, msgtype), k))) # noqa: B023
        out[f"{name}_decode_us"] = 1e6 * float(np.median(time_calls(lambda: decode(raw, msgtype), k))) # noqa: B023
    return out


def sim_compute_rtf(ticks: int = 600) -> dict:
    """SimCore.sense + step + building and encoding the tick's messages, no bus: sim s per CPU s."""
    from zenav.common.scenario.params import load
    from zenav.processes.sim.shell import SimCore

    sc = load("default")
    core = SimCore(sc, np.random.default_rng(sc.seed))
    t_sense = t_step = t_msgs = 0.0
    for _ in range(ticks):
        k = core.tick
        t0 = cpu_clock()
        frame = core.sense(with_scan=TOPICS["scan"].due(k))
        t1 = cpu_clock()
        _encode_frame(core, frame)
        t2 = cpu_clock()
        core.step(0.5, 0.2)
        t3 = cpu_clock()
        t_sense += t1 - t0
        t_msgs += t2 - t1
        t_step += t3 - t2
    wall = t_sense + t_step + t_msgs
    return {"rtf": ticks * DT_S / wall, "sense_us": 1e6 * t_sense / ticks, "step_us": 1e6 * t_step / ticks,
            "messages_us": 1e6 * t_msgs / ticks}


def _encode_frame(core, frame) -> list[tuple[str, bytes]]:
    """The bytes publish_frame sends for one frame (same builders, no bus)."""
    from zenav.processes.sim.shell import publish_frame

    class Capture:
        def __init__(self):
            self.sent = []

        def new_tick(self):
            pass

        def publish(self, name, msg, ns, defer=False):
            raw = encode(msg, TOPICS[name].msgtype)
            self.sent.append((name, raw))
            return raw

        def record(self):
            pass

    cap = Capture()
    publish_frame(cap, core, frame)
    return cap.sent


# ---- each process's own work, without the bus -----------------------------------------------------
def process_work_ms(run: Path) -> dict:
    """CPU ms per sim tick of each downstream process's own work on a recorded run, one process
    at a time on this thread, no bus: the recorded inputs through the process's real inbox
    callbacks (decode, checks, re-stamped repeats), its shell's on_tick (Rerun logging included)
    and the encoding and MCAP writing of its outputs. Set against the pipeline's CPU per sim tick,
    the rest is what running as six processes on a shared machine costs (zenoh, wake-ups, the
    scheduler), not the robotics."""
    import importlib
    import logging

    from zenav.common.runtime.node import Context, Inbox, RateLimitedLog, process_parser, scenario_from_flags
    from zenav.common.recording.reader import load_run
    from zenav.common.recording.sinks import McapSink, RerunSink
    from zenav.common.protocol.topics import inputs_of, runs_at

    rec = load_run(run)
    topics = {name: ticks for t in rec.by_process.values() for name, ticks in t.items()}
    last = max(max(v) for v in topics.values())
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "scenario.toml").write_text(rec.scenario_toml())
        for name in ("estimator", "mapper", "planner", "controller"):
            args = process_parser(name, "bench").parse_args(["--scenario", str(tmp / "scenario.toml")])
            log = logging.getLogger(f"bench.{name}")
            log.setLevel(logging.ERROR)
            sc = scenario_from_flags(args)
            rerun, mcap = RerunSink(tmp / f"{name}.rrd", "bench"), McapSink(tmp / f"{name}.mcap")
            ctx = Context(name, args, sc, None, rerun, log, RateLimitedLog(log))
            shell = importlib.import_module(f"zenav.processes.{name}.shell").Shell(ctx)
            inputs = inputs_of(name, "ekf", points=sc.sensors.lidar3d is not None)
            inbox = Inbox(name, inputs, False, ctx.drops)
            feed = [(t, inbox.callback(t)) for t in {i.topic for i in inputs} if t != "clock"]
            feed.append(("clock", inbox.callback("clock")))
            t_in = t_tick = t_out = 0.0
            for k in range(last + 1):
                c0 = cpu_clock()
                for topic_name, cb in feed:
                    for raw in topics.get(topic_name, {}).get(k, ()):
                        cb(raw)
                c1 = cpu_clock()
                t_in += c1 - c0
                got = inbox.take(k, 0.0) if runs_at(name, k) else None
                if got is None:
                    continue
                c1 = cpu_clock()
                rerun.set_tick(k)
                outputs = list(shell.on_tick(k, got))
                c2 = cpu_clock()
                for topic_name, msg in outputs:
                    mcap.write(topic_name, TOPICS[topic_name].msgtype, encode(msg, TOPICS[topic_name].msgtype),
                               tick_to_ns(k))
                c3 = cpu_clock()
                t_tick += c2 - c1
                t_out += c3 - c2
            mcap.close()
            rerun.close()
            n = last + 1
            out[name] = {"inputs_ms": 1e3 * t_in / n, "on_tick_ms": 1e3 * t_tick / n, "outputs_ms": 1e3 * t_out / n,
                         "total_ms": 1e3 * (t_in + t_tick + t_out) / n}
    out["ticks"] = last + 1
    return out


# ---- two processes on loopback: hop latency and the sim-alone ceiling -----------------------------
def _bus_open_retry(connect, timeout_s: float = 30.0, namespace: str = "carter"):
    from zenav.common.runtime.bus import Bus

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return Bus.open(connect=connect, namespace=namespace, connect_timeout_s=2.0)
        except BusError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _spawn_echo(endpoint: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO), RERUN_ANALYTICS="0")
    return subprocess.Popen([sys.executable, "-m", "zenav.processes.tools.bench", "--echo", endpoint], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def echo_main(endpoint: str) -> int:
    """The second process: answers pings (hop namespaces) and clocks (the ceiling namespace)."""
    from zenav.common.runtime.bus import Bus

    bus = _bus_open_retry([endpoint])
    stop = threading.Event()
    keep = []
    for ns_name in HOP_NAMESPACES:
        b = Bus(bus.session, ns_name)
        pong = b.publisher("cmd_vel")
        keep.append(pong)
        b.subscribe("scan", _echo_handler(ns_name, pong))
    ceiling = Bus(bus.session, CEILING_NS)
    cmd = ceiling.publisher("cmd_vel")
    keep.append(cmd)

    def on_clock(raw: bytes) -> None:
        ns = messages.stamp_ns(decode(raw, TOPICS["clock"].msgtype))
        cmd.put(encode(messages.twist_stamped(ns, 0.5, 0.2), TOPICS["cmd_vel"].msgtype))

    ceiling.subscribe("clock", on_clock)
    for name in SIM_TOPICS[:-1]:
        ceiling.subscribe(name, lambda raw: None)
    alive = Bus(bus.session, "bench")
    alive.declare_alive("echo")
    alive.subscribe("events", lambda raw: stop.set())
    while not stop.wait(0.5):
        if os.getppid() == 1:
            break
    bus.close()
    return 0


def _echo_handler(kind: str, pong):
    if kind.startswith("raw"):
        def on_ping(raw: bytes) -> None:
            t1 = time.monotonic_ns()
            t0 = struct.unpack_from("<q", raw)[0]
            t3 = time.monotonic_ns()
            pong.put(struct.pack("<qq", t3, t1 - t0) + raw[16:])
        return on_ping
    msgtype = TOPICS["cmd_vel"].msgtype if kind == "codec_twist" else TOPICS["scan"].msgtype

    def on_msg(raw: bytes) -> None:
        msg = decode(raw, msgtype)
        forward_ns = time.monotonic_ns() - messages.stamp_ns(msg)
        t3 = time.monotonic_ns()
        if kind == "codec_twist":
            reply = messages.twist_stamped(t3, forward_ns * 1e-9, 0.0)
        else:
            reply = messages.laser_scan(t3, msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max,
                                        msg.ranges, scan_time=forward_ns * 1e-9)
        pong.put(encode(reply, msgtype))
    return on_msg


class EchoPeer:
    """The bench's side of the two-process measurements: its session listens, the echo connects."""

    def __init__(self):
        from zenav.common.runtime.bus import Bus
        from zenav.processes.supervisor.shell import free_port

        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.bus = Bus.open(listen=[self.endpoint])
        self.proc = _spawn_echo(self.endpoint)
        seen = threading.Event()
        Bus(self.bus.session, "bench").watch_alive(lambda name, alive: alive and seen.set())
        if not seen.wait(60):
            self.close()
            raise BusError("the bench's echo process did not come up within 60 s")

    def hop(self, kind: str, n: int) -> dict:
        """One-way hop latencies [us] of n ping-pongs (both legs), and the round trip."""
        from zenav.common.runtime.bus import Bus, wait_until_matched

        b = Bus(self.bus.session, kind)
        ping = b.publisher("scan")
        got = threading.Event()
        legs, rtts = [], []
        size = HOP_NAMESPACES[kind]
        msgtype = TOPICS["cmd_vel"].msgtype if kind == "codec_twist" else TOPICS["scan"].msgtype
        ranges = np.random.default_rng(3).uniform(0.5, 20, 271).astype(np.float32)
        state = {"t0": 0}

        def on_pong(raw: bytes) -> None:
            if size is not None:
                t2 = time.monotonic_ns()
                t3, forward = struct.unpack_from("<qq", raw)
            else:
                msg = decode(raw, msgtype)
                t2 = time.monotonic_ns()
                t3 = messages.stamp_ns(msg)
                forward = (msg.twist.linear.x if kind == "codec_twist" else msg.scan_time) * 1e9
            state["last"] = (forward, t2 - t3, t2 - state["t0"])
            got.set()

        b.subscribe("cmd_vel", on_pong)
        wait_until_matched([ping], 10.0)
        sent_bytes = 0
        for i in range(n + 50):
            got.clear()
            t0 = time.monotonic_ns()
            state["t0"] = t0
            if size is not None:
                raw = struct.pack("<qq", t0, 0) + bytes(size - 16)
            elif kind == "codec_twist":
                raw = encode(messages.twist_stamped(t0, 0.5, 0.1), msgtype)
            else:
                raw = encode(messages.laser_scan(t0, -2.35, 0.0174, 0.1, 20.0, ranges), msgtype)
            sent_bytes = len(raw)
            ping.put(raw)
            if not got.wait(1.0):
                continue  # a ping before the echo's publisher matched; the next one goes through
            if i >= 50:
                forward, back, rtt = state["last"]
                legs += [forward / 1e3, back / 1e3]
                rtts.append(rtt / 1e3)
        d, r = dist(legs), dist(rtts)
        return {"bytes": float(sent_bytes), "p50_us": d["p50"], "p99_us": d["p99"], "rtt_p50_us": r["p50"],
                "samples": float(len(rtts))}

    def sim_ceiling(self, ticks: int) -> dict:
        """The sim's own loop (sense, publish every topic, wait for cmd_vel k, step) on this bus,
        with the echo answering each clock: sim s per wall s, nothing of the pipeline running."""
        from zenav.common.runtime.bus import Bus, wait_until_matched
        from zenav.common.runtime.node import Outbox, RateLimitedLog, setup_logging
        from zenav.common.recording.sinks import NullMcap
        from zenav.common.scenario.params import load
        from zenav.processes.sim.shell import CommandInbox, SimCore, publish_frame

        sc = load("default")
        core = SimCore(sc, np.random.default_rng(sc.seed))
        b = Bus(self.bus.session, CEILING_NS)
        outbox = Outbox(b, list(SIM_TOPICS), NullMcap())
        commands = CommandInbox(RateLimitedLog(setup_logging("bench")))
        b.subscribe("cmd_vel", commands.on_payload)
        wait_until_matched(list(outbox._pubs.values()), 10.0)
        stale = 0
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        for _ in range(ticks):
            k = core.tick
            frame = core.sense(with_scan=TOPICS["scan"].due(k))
            publish_frame(outbox, core, frame)
            cmd = commands.wait(k, 0.2)
            while cmd is None:
                stale += 1
                outbox.resend()
                cmd = commands.wait(k, 0.2)
            core.step(*cmd)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - cpu0  # this process, zenoh's threads included; the echo's not
        return {"rtf": ticks * DT_S / wall, "tick_us": 1e6 * wall / ticks, "cpu_us_per_tick": 1e6 * cpu / ticks,
                "resends": float(stale)}

    def close(self) -> None:
        from zenav.common.runtime.bus import Bus

        try:
            Bus(self.bus.session, "bench").publisher("events").put(b"stop")
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        finally:
            self.bus.close()


# ---- the pipeline: supervisor + observer + /proc sampler -----------------------------------------
def _clk_tck() -> int:
    return os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            out += [int(x) for x in task.read_text().split()]
        except OSError:
            pass
    return out


def proc_sample(pid: int) -> dict | None:
    """cpu_s (utime + stime), rss_mb, hwm_mb and the process name (`-m processes.X` -> X) of pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()
    cpu = (int(fields[11]) + int(fields[12])) / _clk_tck()  # utime, stime: fields 14, 15 of stat
    mem = {k: int(v.split()[0]) / 1024 for k, v in
           (line.split(":", 1) for line in status.splitlines() if line.startswith(("VmHWM", "VmRSS")))}
    name = next((c.decode().split(".")[-1] for c, prev in zip(cmd[1:], cmd) if prev == b"-m"), None)
    if name is None:
        return None  # not one of ours (a helper a library spawned, or a zombie)
    return {"name": name, "cpu_s": cpu, "rss_mb": mem.get("VmRSS", 0.0), "hwm_mb": mem.get("VmHWM", 0.0),
            "threads": thread_cpu(pid)}


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds by thread group: the Python main thread, the other Python threads (zenoh's
    subscriber callbacks run on them), and native threads by name without their number (zenoh's
    tx-/rx-/acc-, Rerun's batcher and writer)."""
    out: dict[str, float] = defaultdict(float)
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            comm = (task / "comm").read_text().strip()
            stat = (task / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if task.name == str(pid):
            group = "python main thread"
        elif comm == "python" or comm.startswith("python"):
            group = "python other threads (zenoh callbacks, BLAS)"
        else:
            group = re.sub(r"\d+$", "", comm)
        out[group] += (int(fields[11]) + int(fields[12])) / _clk_tck()
    return dict(out)


class ProcSampler(threading.Thread):
    """Samples the supervisor and its children every `period_s`; keeps the timeline."""

    def __init__(self, pid: int, period_s: float = 0.2):
        super().__init__(daemon=True)
        self.pid, self.period_s = pid, period_s
        self.timeline: list[tuple[float, dict[str, dict]]] = []
        self.pids: dict[str, int] = {}
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.is_set():
            now = time.monotonic()
            snap = {}
            for pid in [self.pid] + _children(self.pid):
                s = proc_sample(pid)
                if s is not None:
                    snap[s["name"]] = s
                    self.pids[s["name"]] = pid
            if snap:
                self.timeline.append((now, snap))
            self.done.wait(self.period_s)

    def cpu_between(self, name: str, t_a: float, t_b: float, thread: str | None = None) -> float | None:
        """CPU seconds `name` (or one of its thread groups) used between wall times t_a and t_b,
        from the samples inside, scaled to the whole interval."""
        pts = [(t, s[name]["cpu_s"] if thread is None else s[name]["threads"].get(thread, 0.0))
               for t, s in self.timeline if name in s]
        inside = [p for p in pts if t_a <= p[0] <= t_b]
        if len(inside) < 2:
            return None
        (ta, ca), (tb, cb) = inside[0], inside[-1]
        return (cb - ca) * (t_b - t_a) / (tb - ta) if tb > ta else None

    def last(self, name: str) -> dict | None:
        for _, s in reversed(self.timeline):
            if name in s:
                return s[name]
        return None


class TickObserver:
    """Subscribes to clock and cmd_vel of a run; first-arrival monotonic time per tick."""

    def __init__(self, bus):
        self.clock: dict[int, float] = {}
        self.cmd: dict[int, float] = {}
        self.lock = threading.Lock()
        bus.subscribe("clock", self._on("clock", self.clock))
        bus.subscribe("cmd_vel", self._on("cmd_vel", self.cmd))

    def _on(self, name: str, into: dict):
        msgtype = TOPICS[name].msgtype

        def cb(raw: bytes) -> None:
            t = time.monotonic()
            try:
                k = ns_to_tick(messages.stamp_ns(decode(raw, msgtype)))
            except (CodecError, MessageRejected, AttributeError):
                return
            with self.lock:
                into.setdefault(k, t)
        return cb

    def figures(self, realtime: bool = False) -> dict:
        with self.lock:
            clock, cmd = dict(self.clock), dict(self.cmd)
        if len(clock) < 2:
            return {"ticks": len(clock)}
        ks = sorted(clock)
        lat = [1e3 * (cmd[k] - clock[k]) for k in ks if k in cmd]
        periods = [1e3 * (clock[b] - clock[a]) for a, b in zip(ks, ks[1:]) if b == a + 1]
        span = clock[ks[-1]] - clock[ks[0]]
        return {"ticks": len(ks), "first_tick": ks[0], "last_tick": ks[-1], "missing_ticks": ks[-1] - ks[0] + 1 - len(ks),
                "t_first": clock[ks[0]], "t_last": clock[ks[-1]],
                "steady_rtf": (ks[-1] - ks[0]) * DT_S / span if span > 0 else None,
                "tick_latency_ms": dist(lat), "tick_period_ms": dist(periods), **(self._schedule(ks, clock) if realtime else {})}

    @staticmethod
    def _schedule(ks: list[int], clock: dict) -> dict:
        """Realtime: how far each clock came behind the 60 Hz schedule set by the earliest one; a tick
        more than one period behind is late (the sim then catches up, so none is skipped)."""
        behind = np.array([clock[k] - clock[ks[0]] - (k - ks[0]) * DT_S for k in ks])
        behind -= behind.min()
        return {"behind_schedule_ms": dist(1e3 * behind), "late_ticks": int((behind > DT_S).sum())}


def run_pipeline(workdir: Path, record: bool, extra: list[str] = (), py_spy: str | None = None,
                 profile_s: float = 0.0, realtime: bool = False, keep_profiles: Path | None = None,
                 on_recording=None) -> dict:
    """One `zenav run` on default with a bench observer on its bus and a /proc sampler;
    on_recording(run folder) is called before the folder is removed."""
    from zenav.processes.supervisor.shell import free_port

    out = Path(tempfile.mkdtemp(prefix="run-", dir=workdir))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cmd = [sys.executable, "-m", "zenav.processes.supervisor", "run", "--scenario", "default", "--out", str(out),
           "--quiet", "--listen", endpoint, *extra]
    if not record:
        cmd.append("--no-record")
    if realtime:
        cmd.append("--realtime")
    env = dict(os.environ, PYTHONPATH=str(REPO), RERUN_ANALYTICS="0")
    t_start = time.monotonic()
    sup = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sampler = ProcSampler(sup.pid)
    sampler.start()
    bus = None
    spies: list[subprocess.Popen] = []
    try:
        bus = _bus_open_retry([endpoint], 60.0)
        observer = TickObserver(bus)
        if py_spy and profile_s > 0:
            spies = _start_py_spy(py_spy, sup.pid, observer, profile_s, out)
        log, _ = sup.communicate(timeout=600)
    finally:
        sampler.done.set()
        sampler.join()
        if sup.poll() is None:
            sup.kill()
            sup.wait()
        for s in spies:
            try:
                s.wait(30)
            except subprocess.TimeoutExpired:
                s.kill()
                s.wait()
        if bus is not None:
            bus.close()
    wall = time.monotonic() - t_start
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    fig = observer.figures(realtime)
    res = {"record": record, "realtime": realtime, "exit_code": sup.returncode, "outcome": summary.get("outcome"),
           "sim_time_s": summary.get("sim_time_s"), "summary_rtf": summary.get("realtime_factor"),
           "supervisor_wall_s": summary.get("wall_time_s"), "bench_wall_s": wall,
           "startup_s": fig["t_first"] - t_start if "t_first" in fig else None,
           # the sim's own measure (clock k sent -> cmd_vel k held, its perf_counter), recorded runs only
           "sim_tick_latency_ms": get(summary, "process_stats", "sim", "tick_latency_ms"),
           # realtime: the sim's own measure of how far behind schedule its clocks went out
           "sim_behind_schedule_ms": get(summary, "process_stats", "sim", "behind_schedule_ms"),
           "sim_late_ticks": get(summary, "process_stats", "sim", "late_ticks"),
           **{k: v for k, v in fig.items() if not k.startswith("t_")}}
    if sup.returncode not in (0, 1) or "t_first" not in fig:
        res["log_tail"] = log[-2000:]
    procs = {}
    sim_s = (fig["last_tick"] - fig["first_tick"]) * DT_S if "t_first" in fig else 0
    for name in sorted({n for _, s in sampler.timeline for n in s}):
        last = sampler.last(name)
        steady = sampler.cpu_between(name, fig["t_first"], fig["t_last"]) if sim_s else None
        procs[name] = {"cpu_s_total": last["cpu_s"], "peak_rss_mb": last["hwm_mb"],
                       "cpu_s_per_sim_s": steady / sim_s if steady is not None and sim_s else None}
        if steady and sim_s:
            groups = {g: sampler.cpu_between(name, fig["t_first"], fig["t_last"], g) for g in last["threads"]}
            procs[name]["threads_cpu_s_per_sim_s"] = {g: round(v / sim_s, 4) for g, v in
                                                      sorted(groups.items(), key=lambda kv: -(kv[1] or 0)) if v and v > 0}
    res["processes"] = procs
    if spies:
        res["profile"] = {}
        for f in sorted(out.glob("*.pyspy.txt")):
            name = f.name.removesuffix(".pyspy.txt")
            # py-spy sees Python threads only: their CPU is what its shares divide
            threads = procs.get(name, {}).get("threads_cpu_s_per_sim_s", {})
            cpu = sum(v for g, v in threads.items() if g.startswith("python"))
            res["profile"][name] = profile_summary(f, cpu * 1e3 / CLOCK_HZ if cpu else None)
            if keep_profiles is not None:
                keep_profiles.mkdir(parents=True, exist_ok=True)
                shutil.copy(f, keep_profiles / f.name)
    if on_recording is not None and summary:
        res["work"] = _safe(lambda: on_recording(out))
    shutil.rmtree(out, ignore_errors=True)
    return res


def _start_py_spy(py_spy: str, sup_pid: int, observer: TickObserver, duration_s: float, out: Path):
    """Once the first clock is heard: py-spy record, one per process, for duration_s."""
    deadline = time.monotonic() + 120
    while not observer.clock and time.monotonic() < deadline:
        time.sleep(0.05)
    spies = []
    for pid in [sup_pid] + _children(sup_pid):
        s = proc_sample(pid)
        if s is None:
            continue
        spies.append(subprocess.Popen(
            [py_spy, "record", "--pid", str(pid), "--rate", "100", "--nonblocking", "--format", "raw",
             "--duration", str(max(1, int(duration_s))), "--output", str(out / f"{s['name']}.pyspy.txt")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    return spies


def profile_summary(raw_path: Path, cpu_ms_per_tick: float | None = None, top: int = 12) -> dict:
    """py-spy raw (collapsed) stacks -> samples, top self and inclusive frames (file:line dropped) as
    [frame, % of the process's busy samples, ms per tick]: the share times the process's measured
    CPU ms per tick (py-spy counts a runnable thread as busy, so shares, not its counts, are used)."""
    self_c, incl = Counter(), Counter()
    total = waiting = no_python = 0
    if not raw_path.exists():
        return {"samples": 0}
    for line in raw_path.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not n.isdigit():
            continue
        frames = [re.sub(r":\d+\)$", ")", f) for f in stack.split(";")
                  if f and not f.startswith(("process ", "thread "))]
        if not frames:
            no_python += int(n)  # a thread py-spy caught without any Python frame (native only)
            continue
        if frames[-1].startswith(WAIT_FRAMES):
            waiting += int(n)  # blocked (lock, event, zenoh's channel): no CPU, whatever py-spy thought
            continue
        total += int(n)
        if frames:
            self_c[frames[-1]] += int(n)
        for f in set(frames):
            incl[f] += int(n)

    def pct(c):
        return [[f, round(100 * k / total, 1), None if cpu_ms_per_tick is None else round(cpu_ms_per_tick * k / total, 3)]
                for f, k in c.most_common(top)]

    skip = ("<module>", "_bootstrap", "Thread.run", "runpy", "main (")
    incl_top = Counter({f: k for f, k in incl.items() if not any(s in f for s in skip)})
    return {"samples": total, "waiting_samples": waiting, "no_python_frame_samples": no_python, "cpu_ms_per_tick": cpu_ms_per_tick, "self_pct": pct(self_c),
            "inclusive_pct": pct(incl_top)}


def realtime_soak(workdir: Path, seconds: float) -> dict:
    """--realtime for `seconds` of sim time (slow cruise so the goal is not reached first): ticks
    published more than one period behind the wall clock count as missed."""
    res = run_pipeline(workdir, record=True, realtime=True,
                       extra=["--set", f"time_limit_s={seconds}", "--set", "controller.cruise_speed_mps=0.05"])
    return res


# ---- the report -----------------------------------------------------------------------------------
def machine() -> dict:
    cpu = "unknown"
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "load_avg_at_start": list(os.getloadavg()),
            "python": platform.python_version(), "platform": platform.platform()}


def get(d, *path):
    """d[path[0]][path[1]]..., or None where any step is missing."""
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def targets(res: dict) -> list[dict]:
    """The issue's targets against the medians; where one is missed, by what factor."""
    out = []

    def add(name, measured, target, higher_is_better=True):
        if measured is None:
            out.append({"target": name, "measured": None, "goal": target, "met": False, "factor_short": None})
            return
        met = measured >= target if higher_is_better else measured <= target
        if higher_is_better:
            short = target / measured if measured > 0 else math.inf
        else:
            short = measured / target if target > 0 else measured
        out.append({"target": name, "measured": measured, "goal": target, "met": bool(met),
                    "factor_short": None if met else short})

    rtf = get(res, "pipeline", "record", "steady_rtf", "median")
    add("lockstep pipeline with recording, steady real-time factor (x)", rtf, TARGET_RTF)
    add("same, summary real-time factor incl. start-up (x)", get(res, "pipeline", "record", "summary_rtf", "median"),
        TARGET_RTF)
    add("pipeline share of the sim-alone ceiling", get(res, "pipeline", "share_of_ceiling"), TARGET_SHARE)
    rec = get(res, "pipeline", "record") or {}
    sim_own = get(rec, "sim_tick_latency_p99_ms", "median")  # the sim's own clock when it recorded one
    add(f"tick latency p99, {'sim-measured' if sim_own is not None else 'observer'} (ms)",
        sim_own if sim_own is not None else get(rec, "tick_latency_p99_ms", "median"), TARGET_TICK_P99_MS, False)
    growth = get(res, "ops", "mapper_growth_ms") or {}
    key = next((k for k in growth if k.startswith("growth_area")), None)
    add("mapper per-scan cost, 200 m over 40 m map (x)", get(growth, key, "median") if key else None,
        TARGET_MAP_GROWTH, False)
    if "realtime_soak" in res:
        soak = res["realtime_soak"]
        # late by the sim's own clock (the observer, a Python process beside six others, hears
        # some clocks late itself: 5 late by it and none by the sim in a 120 s soak); missing by the
        # observer (a tick never heard)
        late = soak.get("sim_late_ticks")
        add("realtime: late (by the sim's clock) or missing ticks over the soak",
            float((late if late is not None else soak.get("late_ticks", 0)) + soak.get("missing_ticks", 0)), 0, False)
    return out


def pipeline_block(runs: list[dict]) -> dict:
    keys = ("steady_rtf", "summary_rtf", "startup_s", "bench_wall_s", "sim_time_s")
    out = {k: spread([r.get(k) for r in runs]) for k in keys}
    out["tick_latency_p50_ms"] = spread([r.get("tick_latency_ms", {}).get("p50") for r in runs])
    out["tick_latency_p99_ms"] = spread([r.get("tick_latency_ms", {}).get("p99") for r in runs])
    out["tick_period_p50_ms"] = spread([r.get("tick_period_ms", {}).get("p50") for r in runs])
    out["sim_tick_latency_p50_ms"] = spread([get(r, "sim_tick_latency_ms", "p50") for r in runs])
    out["sim_tick_latency_p99_ms"] = spread([get(r, "sim_tick_latency_ms", "p99") for r in runs])
    names = sorted({n for r in runs for n in r.get("processes", {})})
    out["processes"] = {n: {"cpu_s_per_sim_s": spread([r["processes"].get(n, {}).get("cpu_s_per_sim_s") for r in runs]),
                            "cpu_s_total": spread([r["processes"].get(n, {}).get("cpu_s_total") for r in runs]),
                            "peak_rss_mb": spread([r["processes"].get(n, {}).get("peak_rss_mb") for r in runs])}
                        for n in names}
    total = [sum(r["processes"][n]["cpu_s_per_sim_s"] or 0 for n in r["processes"]) for r in runs]
    out["cpu_s_per_sim_s_all"] = spread(total)
    # load-independent: the RTF this CPU use allows on this many idle cores, were it spread perfectly
    out["rtf_bound_idle_cores"] = spread([os.cpu_count() / t if t else None for t in total])
    out["runs"] = runs
    return out


def _work_block(res: dict) -> dict | None:
    """The processes' own work per sim tick (process_work_ms on the first recorded run, the sim's
    from its compute-only figures) against what the pipeline spent per sim tick in CPU."""
    runs = get(res, "pipeline", "record", "runs") or []
    work = runs[0].get("work") if runs else None
    if not isinstance(work, dict) or "error" in work:
        return work
    sim_us = get(res, "sim_alone", "compute_only")
    sim_ms = None
    if isinstance(sim_us, dict) and "step_us" in sim_us:
        sim_ms = sum(sim_us[k]["median"] for k in ("sense_us", "step_us", "messages_us")) / 1e3
    per = {n: v["total_ms"] for n, v in work.items() if isinstance(v, dict)}
    if sim_ms is not None:
        per["sim"] = sim_ms
    cpu = get(res, "pipeline", "record", "cpu_s_per_sim_s_all", "median")
    spent = cpu * 1e3 / CLOCK_HZ if cpu else None
    total = sum(per.values())
    return {"by_process_ms_per_tick": per, "work_ms_per_tick": total, "pipeline_cpu_ms_per_tick": spent,
            "work_share_of_cpu": total / spent if spent else None,
            "rtf_bound_work_only": os.cpu_count() * 1e3 * DT_S / total if total else None,
            "detail": work}


def _safe(fn) -> dict:
    """A measurement whose core API moved on records the error instead of ending the bench."""
    try:
        return fn()
    except Exception as exc:  # any core's failure: the other figures still matter
        return {"error": f"{type(exc).__name__}: {exc}"}


def run_bench(args) -> dict:
    quick = args.quick
    reps = 1 if quick else args.repeats
    work = Path(tempfile.mkdtemp(prefix="zenav-bench-"))
    res: dict = {"machine": machine(), "quick": quick, "repeats": reps}
    t0 = time.monotonic()
    step = _progress(t0)
    n_small = 300 if quick else 2000
    ops = {
        "ekf_step_us": lambda: repeated(lambda: ekf_step_us(n_small), reps),
        "controller_step_us": lambda: repeated(lambda: controller_step_us(n_small), reps),
        "inflation_ms": lambda: repeated(lambda: inflation_ms(5 if quick else 20), reps),
        "mapper_default_ms": lambda: repeated(lambda: mapper_default_ms(5 if quick else 10), reps),
        # the 200 m map is 16 M cells: two repeats of 10 scans per size keep the bench inside 5 minutes
        "mapper_growth_ms": lambda: repeated(lambda: mapper_growth_ms(scans=3 if quick else 10), min(reps, 2)),
        # 20 plans are the samples; repeating them costs seconds per repeat
        "ompl_solve_ms": lambda: repeated(lambda: ompl_solve_ms(5 if quick else 20), 1),
        "codec_us": lambda: repeated(lambda: codec_us(100 if quick else 500), reps),
    }
    res["ops"] = {"mapper_method": mapper_method()}
    for name, fn in ops.items():
        step(name)
        res["ops"][name] = _safe(fn)
    step("sim alone")
    res["sim_alone"] = {"compute_only": _safe(lambda: repeated(lambda: sim_compute_rtf(120 if quick else 600), reps))}
    peer = EchoPeer()
    try:
        res["sim_alone"]["bus_lockstep"] = _safe(lambda: repeated(lambda: peer.sim_ceiling(300 if quick else 1200), reps))
        step("zenoh hops")
        res["hop_latency"] = {k: _safe(lambda k=k: repeated(lambda: peer.hop(k, 200 if quick else 1000), reps))
                              for k in HOP_NAMESPACES}
    finally:
        peer.close()
    pipe_reps = 1 if quick else args.pipeline_repeats
    limit = min(args.time_limit_s, 10.0) if quick and args.time_limit_s else args.time_limit_s
    extra = ["--set", f"time_limit_s={limit}"] if limit else []
    res["pipeline"] = {}
    for record in (True, False):
        label = "record" if record else "no_record"
        runs = []
        for i in range(pipe_reps):
            step(f"pipeline {label} {i + 1}/{pipe_reps}")
            hook = process_work_ms if record and i == 0 else None
            runs.append(run_pipeline(work, record, extra, on_recording=hook))
        res["pipeline"][label] = pipeline_block(runs)
    res["work"] = _work_block(res)
    rtf = res["pipeline"]["record"]["steady_rtf"]["median"]
    ceiling = get(res, "sim_alone", "bus_lockstep", "rtf", "median")
    res["pipeline"]["share_of_ceiling"] = rtf / ceiling if rtf and ceiling else None
    if args.profile and not quick:
        step(f"py-spy profile ({args.profile_s:.0f} s)")
        prof = run_pipeline(work, True, extra, py_spy=args.py_spy, profile_s=args.profile_s,
                            keep_profiles=args.out.with_suffix(".pyspy"))
        res["profile"] = {"run": {k: v for k, v in prof.items() if k != "profile"}, "by_process": prof.get("profile", {})}
    if args.realtime_soak and not quick:
        step(f"realtime soak {args.realtime_soak:.0f} s")
        soak = realtime_soak(work, args.realtime_soak)
        res["realtime_soak"] = soak
    res["targets"] = targets(res)
    res["bench_wall_s"] = time.monotonic() - t0
    shutil.rmtree(work, ignore_errors=True)
    return res


def _progress(t0: float):
    def step(what: str) -> None:
        print(f"[{time.monotonic() - t0:6.1f} s] {what}", file=sys.stderr, flush=True)
    return step


def table(res: dict) -> str:
    def mm(s, fmt=".2f"):
        if not isinstance(s, dict) or s.get("median") is None:
            return "n/a"
        return f"{s['median']:{fmt}}  [{s['min']:{fmt}} .. {s['max']:{fmt}}]"

    lines = [f"zenav bench on {res['machine']['cpu']} ({res['machine']['cores']} cores, load "
             f"{res['machine']['load_avg_at_start'][0]:.1f}), median [min .. max] over repeats"]
    for label, p in res["pipeline"].items():
        if not isinstance(p, dict):
            continue
        lines += [f"pipeline ({label}): steady RTF {mm(p['steady_rtf'])} x, summary RTF {mm(p['summary_rtf'])} x, "
                  f"start-up {mm(p['startup_s'], '.1f')} s",
                  f"  CPU s per sim s, all processes {mm(p['cpu_s_per_sim_s_all'], '.3f')}: at most "
                  f"{mm(p['rtf_bound_idle_cores'], '.1f')} x on {res['machine']['cores']} idle cores",
                  f"  tick latency (observer) p50 {mm(p['tick_latency_p50_ms'])} ms, p99 {mm(p['tick_latency_p99_ms'])} ms; "
                  f"(sim's own) p50 {mm(p['sim_tick_latency_p50_ms'])} ms, p99 {mm(p['sim_tick_latency_p99_ms'])} ms"]
        for n, q in p["processes"].items():
            lines.append(f"  {n:>11}: {mm(q['cpu_s_per_sim_s'], '.3f')} CPU s / sim s, "
                         f"peak {mm(q['peak_rss_mb'], '.0f')} MB")
            threads = p["runs"][0]["processes"].get(n, {}).get("threads_cpu_s_per_sim_s") if p["runs"] else None
            if threads:
                lines.append("               " + ", ".join(f"{g} {v:.3f}" for g, v in list(threads.items())[:4]))
    soak = res.get("realtime_soak")
    if isinstance(soak, dict) and "ticks" in soak:
        b, ob = soak.get("sim_behind_schedule_ms") or {}, soak.get("behind_schedule_ms") or {}
        lines.append(f"realtime soak: {soak['ticks']} ticks, {soak.get('missing_ticks')} missing; by the sim's clock "
                     f"{soak.get('sim_late_ticks')} late, behind schedule p50 {b.get('p50', math.nan):.1f} / p99 "
                     f"{b.get('p99', math.nan):.1f} / max {b.get('max', math.nan):.1f} ms; as the observer heard them "
                     f"{soak.get('late_ticks')} late (max {ob.get('max', math.nan):.1f} ms)")
    w = res.get("work")
    if isinstance(w, dict) and "by_process_ms_per_tick" in w:
        lines.append("each process's own work, no bus (recorded default run; CPU ms per sim tick): "
                     + ", ".join(f"{n} {v:.2f}" for n, v in w["by_process_ms_per_tick"].items())
                     + f"; all {w['work_ms_per_tick']:.2f} ms of the pipeline's "
                     + ("n/a" if w["pipeline_cpu_ms_per_tick"] is None else f"{w['pipeline_cpu_ms_per_tick']:.2f}")
                     + " ms (the rest: zenoh, wake-ups, the scheduler); the work alone allows "
                     + f"{w['rtf_bound_work_only']:.1f} x on {res['machine']['cores']} cores")
    share = res["pipeline"].get("share_of_ceiling")
    lines.append(f"sim alone over the bus (ceiling): {mm(get(res, 'sim_alone', 'bus_lockstep', 'rtf'), '.1f')} x "
                 f"({mm(get(res, 'sim_alone', 'bus_lockstep', 'tick_us'), '.0f')} us/tick); compute only "
                 f"{mm(get(res, 'sim_alone', 'compute_only', 'rtf'), '.1f')} x; "
                 f"pipeline share {'n/a' if share is None else f'{100 * share:.1f} %'}")
    for k, h in res.get("hop_latency", {}).items():
        lines.append(f"hop {k:>12} ({mm(get(h, 'bytes'), '.0f')} B): p50 {mm(get(h, 'p50_us'), '.0f')} us, "
                     f"p99 {mm(get(h, 'p99_us'), '.0f')} us")
    ops = res["ops"]
    lines.append(f"EKF step {mm(get(ops, 'ekf_step_us', 'p50'), '.1f')} us, controller step "
                 f"{mm(get(ops, 'controller_step_us', 'p50'), '.1f')} us, inflation {mm(get(ops, 'inflation_ms', 'p50'))} ms, "
                 f"OMPL solve p50 {mm(get(ops, 'ompl_solve_ms', 'p50'), '.1f')} ms")
    lines.append(f"mapper on default, per scan: core {mm(get(ops, 'mapper_default_ms', 'core_p50'), '.2f')} ms, "
                 f"map+costmap messages {mm(get(ops, 'mapper_default_ms', 'messages_p50'), '.2f')} ms")
    lines.append(f"mapper per scan ({ops.get('mapper_method')}):")
    for k, v in (ops.get("mapper_growth_ms") or {}).items():
        lines.append(f"  {k:>22}: {mm(v, '.3f')}")
    for k, v in ops.items():
        if isinstance(v, dict) and "error" in v:
            lines.append(f"  {k}: ERROR {v['error']}")
    lines.append("targets:")
    for t in res["targets"]:
        verdict = "met" if t["met"] else (f"short by x{t['factor_short']:.2f}" if t.get("factor_short") else "not met")
        meas = "n/a" if t["measured"] is None else f"{t['measured']:.3g}"
        lines.append(f"  {'OK ' if t['met'] else 'GAP'} {t['target']}: {meas} (goal {t['goal']}) {verdict}")
    if "profile" in res:
        lines.append("profile (py-spy, % of samples while ticking):")
        for name, p in res["profile"]["by_process"].items():
            top = ", ".join(f"{f.split(' (')[0]} {v}%" + ("" if ms is None else f" {ms:.2f} ms")
                            for f, v, ms in p.get("inclusive_pct", [])[:6])
            per_tick = p.get("cpu_ms_per_tick")
            lines.append(f"  {name:>11} ({p.get('samples', 0)} samples, "
                         f"{'n/a' if per_tick is None else f'{per_tick:.2f}'} CPU ms/tick): {top}")
    lines.append(f"bench wall time {res['bench_wall_s']:.0f} s")
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="zenav bench", description="Benchmark the pipeline on this machine.")
    p.add_argument("--out", type=Path, default=Path("bench.json"), help="JSON output (default bench.json)")
    p.add_argument("--quick", action="store_true", help="fewer samples, one pipeline run each, no soak")
    p.add_argument("--repeats", type=int, default=3, help="repeats of the cheap measurements (default 3)")
    p.add_argument("--pipeline-repeats", type=int, default=3, help="pipeline runs per mode (default 3)")
    p.add_argument("--time-limit-s", type=float, default=20.0,
                   help="sim seconds each pipeline run lasts at most (default 20; --quick 10; 0: to the goal)")
    p.add_argument("--realtime-soak", type=float, default=0.0, metavar="SECONDS",
                   help="also run --realtime this long and count late ticks (default off)")
    p.add_argument("--profile", action="store_true",
                   help="one more recorded run, each process sampled by py-spy while ticking (about 1 min more)")
    p.add_argument("--py-spy", default=shutil.which("py-spy"), metavar="PATH",
                   help="the py-spy executable for --profile (default: from PATH)")
    p.add_argument("--profile-s", type=float, default=15.0, help="py-spy duration once ticking (default 15)")
    p.add_argument("--echo", default=None, help=argparse.SUPPRESS)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    if args.echo:
        return echo_main(args.echo)
    if args.repeats < 1 or args.pipeline_repeats < 1:
        print("zenav bench: --repeats and --pipeline-repeats must be >= 1", file=sys.stderr)
        return 2
    if args.profile and not (args.py_spy and Path(args.py_spy).exists()):
        print(f"zenav bench: --profile needs py-spy (pip install py-spy, or --py-spy PATH); got {args.py_spy}",
              file=sys.stderr)
        return 2
    res = run_bench(args)
    args.out.write_text(json.dumps(res, indent=2, default=_jsonable))
    print(table(res))
    print(f"wrote {args.out}")
    return 0


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, defaultdict):
        return dict(v)
    raise TypeError(f"not JSON serialisable: {type(v)}")


if __name__ == "__main__":
    raise SystemExit(main())
