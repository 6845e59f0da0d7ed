"""Two processes on loopback: zenoh hop latency (raw bytes and through the codec) and the sim-alone
ceiling (the sim's own loop over the bus, a second process answering each clock with a cmd_vel)."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import threading
import time

import numpy as np
from zenav.common.errors import BusError
from zenav.common.protocol import messages
from zenav.common.protocol.clock import DT_S
from zenav.common.protocol.codec import decode, encode
from zenav.common.protocol.topics import TOPICS
from zenav.processes.tools import REPO
from zenav.processes.tools.bench.stats import dist

HOP_NAMESPACES = {"raw_64B": 64, "raw_1500B": 1500, "codec_twist": None, "codec_scan": None}
CEILING_NS = "ceiling"
SIM_TOPICS = ("ground_truth/odom", "odom", "imu", "scan", "clock")


def bus_open_retry(connect, timeout_s: float = 30.0, namespace: str = "carter"):
    """Bus.open(connect=...), retried every 0.2 s until timeout_s while the other side comes up."""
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
    env = dict(os.environ, RERUN_ANALYTICS="0")
    return subprocess.Popen([sys.executable, "-m", "zenav.processes.tools.bench", "--echo", endpoint], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def echo_main(endpoint: str) -> int:
    """The second process: answers pings (hop namespaces) and clocks (the ceiling namespace)."""
    from zenav.common.runtime.bus import Bus

    bus = bus_open_retry([endpoint])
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


def _ping(kind: str, t0: int, msgtype: str, ranges: np.ndarray) -> bytes:
    """The payload of one ping of `kind` sent at monotonic t0 [ns]."""
    size = HOP_NAMESPACES[kind]
    if size is not None:
        return struct.pack("<qq", t0, 0) + bytes(size - 16)
    if kind == "codec_twist":
        return encode(messages.twist_stamped(t0, 0.5, 0.1), msgtype)
    return encode(messages.laser_scan(t0, -2.35, 0.0174, 0.1, 20.0, ranges), msgtype)


class EchoPeer:
    """The bench's side of the two-process measurements: its session listens, the echo connects."""

    def __init__(self):
        from zenav.common.runtime.bus import Bus
        from zenav.common.runtime.spawn import free_port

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
            raw = _ping(kind, t0, msgtype, ranges)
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
        from zenav.common.protocol import messages
        from zenav.common.protocol.topics import inputs_of
        from zenav.common.recording.sinks import NullMcap
        from zenav.common.runtime.bus import Bus, wait_until_matched
        from zenav.common.runtime.inbox import Inbox
        from zenav.common.runtime.logs import RateLimitedLog, setup_logging
        from zenav.common.runtime.outbox import Outbox
        from zenav.common.scenario.load import load
        from zenav.processes.sim.core import SimCore
        from zenav.processes.sim.shell import publish_frame

        sc = load("default")
        core = SimCore(sc, np.random.default_rng(sc.seed))
        b = Bus(self.bus.session, CEILING_NS)
        outbox = Outbox(b, list(SIM_TOPICS), NullMcap())
        commands = Inbox("sim", inputs_of("sim"), False, RateLimitedLog(setup_logging("bench")))
        commands.start_at(0)
        b.subscribe("cmd_vel", commands.callback("cmd_vel"), inline=True)  # as the sim's own
        wait_until_matched(list(outbox._pubs.values()), 10.0)
        stale = 0
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        for _ in range(ticks):
            k = core.tick
            frame = core.sense(with_scan=TOPICS["scan"].due(k))
            publish_frame(outbox, core, frame)
            inputs = commands.take(k, 0.2)
            while inputs is None:
                stale += 1
                outbox.resend()
                inputs = commands.take(k, 0.2)
            core.step(*messages.twist_vw(inputs["cmd_vel"]))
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
