"""A controller or estimator gone in a lockstep run: the process is stopped (SIGSTOP, so no restart
comes), sim time stops with the robot standing still; after the sim's 10 s wall timeout its
watchdog brakes that tick within the deceleration limit; the hung process is then SIGKILLed, is
restarted and the run reaches the goal. Both in one run, one after the other."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from zenav.common.protocol import messages
from zenav.common.protocol.clock import DT_S, ns_to_tick
from zenav.common.protocol.codec import decode
from zenav.common.protocol.topics import TOPICS
from zenav.common.recording.reader import read_mcap
from zenav.common.runtime.bus import Bus
from zenav.common.runtime.spawn import free_port
from zenav.common.scenario.load import load
from zenav.processes.sim.shell import LOCKSTEP_TIMEOUT_S
from tests.integration.runs import no_run_left_behind  # noqa: F401 - a fixture, autouse
from tests.integration.runs import SimClock, assert_recordings_whole, pids_of, start_run, wait_for_line

STOPPED_FOR_S = LOCKSTEP_TIMEOUT_S + 1.5  # [s] wall: past the sim's timeout, with its re-sends
SETTLE_S = 0.5  # [s] wall after the stop for what was in flight to land


class GroundTruthTap:
    """(wall time, tick, x, y) of every ground_truth/odom the bus carries, re-sends included."""

    def __init__(self, bus: Bus):
        self.lock = threading.Lock()
        self.rows: list[tuple[float, int, float, float]] = []
        bus.subscribe("ground_truth/odom", self._on)

    def _on(self, raw: bytes) -> None:
        msg = decode(raw, TOPICS["ground_truth/odom"].msgtype)
        x, y = messages.odometry_state(msg)[:2]
        with self.lock:
            self.rows.append((time.monotonic(), ns_to_tick(messages.stamp_ns(msg)), x, y))

    def between(self, t0: float, t1: float) -> list[tuple[float, int, float, float]]:
        with self.lock:
            return [r for r in self.rows if t0 <= r[0] <= t1]


def sim_speeds(path) -> dict[int, float]:
    """tick -> ground-truth forward speed [m/s] from the sim's MCAP."""
    out = {}
    for topic, msgtype, log_ns, raw in read_mcap(path):
        if topic.endswith("/ground_truth/odom"):
            out.setdefault(ns_to_tick(log_ns), float(messages.odometry_state(decode(raw, msgtype))[3]))
    return out


STOPPED = ("controller", "estimator")  # in this order, in one run


@dataclass
class Stops:
    out: Path
    stdout: str
    stderr: str
    returncode: int
    frozen: dict[str, list]  # name -> what the bus carried while it was stopped


@pytest.fixture(scope="module")
def stopped_in_turn(tmp_path_factory) -> Stops:
    """One `default` run: the controller stopped (SIGSTOP) at 4 s of sim time for STOPPED_FOR_S,
    then SIGKILLed; once its restart has rejoined and the robot driven 4 s more, the estimator
    likewise."""
    out = tmp_path_factory.mktemp("lockstep") / "stop_in_turn"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_run(out, "--listen", endpoint)
    frozen = {}
    try:
        assert wait_for_line(out / "sim.log", "all processes ready", 120), "the run did not start"
        with Bus.open(connect=[endpoint]) as bus:
            tap, clock = GroundTruthTap(bus), SimClock(bus)
            at_s = 4.0  # cruising
            for name in STOPPED:
                assert clock.wait_for(at_s, 120, proc), f"no sim time to stop {name}"
                [pid] = pids_of(f"zenav.processes.{name} .*{out}")
                os.kill(pid, signal.SIGSTOP)
                stopped_at = time.monotonic()
                time.sleep(STOPPED_FOR_S)
                frozen[name] = tap.between(stopped_at + SETTLE_S, stopped_at + LOCKSTEP_TIMEOUT_S - 0.5)
                os.kill(pid, signal.SIGKILL)  # a hung process killed: the supervisor restarts it
                assert wait_for_line(out / f"{name}.log", "joining the run at tick", 60), name
                at_s = clock.s + 4.0
        stdout, stderr = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return Stops(out, stdout, stderr, proc.returncode, frozen)


@pytest.mark.parametrize("name", STOPPED)
def test_a_process_gone_in_lockstep_stops_time_then_the_watchdog_brakes(stopped_in_turn, name):
    robot = load("default").robot
    run, frozen = stopped_in_turn, stopped_in_turn.frozen[name]
    out, stdout, stderr = run.out, run.stdout, run.stderr
    assert run.returncode == 0, stdout + stderr
    assert f"{name} exited (code -9); restart 1/3" in stderr, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0

    # while it was gone, sim time stood still and so did the robot: the sim only re-sent its tick
    assert frozen, "the sim sent nothing while waiting (it re-sends its tick every 0.5 s)"
    assert len({r[1] for r in frozen}) == 1, sorted({r[1] for r in frozen})
    assert np.ptp([r[2] for r in frozen]) == 0 and np.ptp([r[3] for r in frozen]) == 0
    # then the watchdog braked that tick, within the deceleration limit, and the sim ticked on
    braked_ticks = [int(ln.split("no cmd_vel for tick ")[1].split()[0])
                    for ln in (out / "sim.log").read_text().splitlines() if "watchdog brakes" in ln]
    ticks = [t for t in braked_ticks if t in (frozen[0][1], frozen[0][1] + 1)]
    assert ticks, (braked_ticks, frozen[0][1])
    tick = ticks[0]  # the first: its successor may be braked too while the restart comes up
    v = sim_speeds(out / "sim.mcap")
    braked = (v[tick] - v[tick + 1]) / DT_S
    print(f"{name} gone: tick {tick} braked by the watchdog, {v[tick]:.3f} -> {v[tick + 1]:.3f} m/s "
          f"({braked:.2f} m/s^2, limit {robot.max_linear_decel_mps2})")
    assert v[tick] > 0.2, "the robot was not moving when the process went"
    assert 0 < braked <= robot.max_linear_decel_mps2
    assert json.loads((out / "sim.stats.json").read_text())["stale_commands"] >= 1
    assert_recordings_whole(out)
