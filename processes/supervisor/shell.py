"""supervisor (`zenav run`): starts the five processes, publishes the goal, watches, stops, reports.

Listens on a free loopback port (or --listen), hands the endpoint to the processes it starts, waits
until every one is ready, publishes goal_pose, then watches `events` (arrived, collision, timeout)
and the processes themselves. On the end condition (or Ctrl-C) it stops everyone with SIGINT, reads
the run's MCAP files back and writes summary.json and TUM trajectories. Exit 0 only when the goal
was reached (ground truth within goal_reached_m) without collision.

Subscribes: events, ground_truth/odom (progress). Publishes: goal_pose.
Goals: goal_pose carries goals[0] and starts the run; the planner and controller then follow the
scenario's goals in order by themselves (common/goals.py), and `arrived` means the last one. The
controller's `waypoint` events say which goal is current; a restarted planner or controller is sent
that one on goal_pose and resumes there (restart.py).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from zenav.common.errors import ZenavError
from zenav.common.evaluation.summary import summarize
from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import encode
from zenav.common.protocol.topics import PROCESSES, SUPERVISOR, TOPICS
from zenav.common.recording.reader import read_mcap
from zenav.common.recording.recovery import mcap_is_complete, recover_mcap, recover_rrd, rrd_is_complete
from zenav.common.recording.blueprint import layout
from zenav.common.recording.live import resolve_viewer
from zenav.common.recording.sinks import McapSink, NullMcap, NullRerun, RerunSink
from zenav.common.runtime.bus import Bus
from zenav.common.runtime.barrier import READY_PREFIX, mesh_barrier, wait_for_tokens
from zenav.common.runtime.flags import OneLineParser, add_common_flags, scenario_from_flags
from zenav.common.runtime.logs import RateLimitedLog, setup_logging
from zenav.common.runtime.security import Link, child_flags
from zenav.common.runtime.signals import on_stop_signals
from zenav.common.runtime.spawn import free_port, process_command, start, stop_all
from zenav.common.runtime.stand_in import external_processes, stand_in
from zenav.common.scenario.params import Scenario
from zenav.processes.supervisor.monitor import (END_KINDS, READY_TIMEOUT_S, STOP_GRACE_S, Monitor,
                                                died_at_start, progress_line, watch)
from zenav.processes.supervisor.restart import Restarts, goal_resender
from zenav.processes.supervisor.run import (connect_endpoint, exit_code, from_monitor, goal_markers,
                                            goal_payload, mark_running, prepare_folder, prior_map,
                                            run_id, split_processes, summary_lines)

# realtime only: niceness of every process but the sim, so that on a busy machine the clock's
# owner is scheduled first
REALTIME_NICE = 5
DISK_LOW_BYTES = 1 << 20  # [bytes] free in the run folder below which recordings count as cut off


def run_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="zenav run", description="Run a scenario end to end and record it.")
    add_common_flags(p)
    p.add_argument("--out", type=Path, default=None, help="run folder (default recordings/<run id>)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--processes", default=",".join(PROCESSES), metavar="NAME,...",
                   help="which processes to start here; the others are started elsewhere with "
                        "`zenav process NAME --connect <this run's --listen endpoint>`")
    p.add_argument("--no-record", action="store_true",
                   help="no MCAP/Rerun output; the summary comes from what the supervisor heard")
    p.add_argument("--external", default="", metavar="NAME,...",
                   help="processes ROS 2 nodes stand in for (e.g. controller): started nowhere, the "
                        "run waits for ROS 2 publishers of what they publish (docs/ros2.md)")
    p.add_argument("--map", type=Path, default=None, metavar="MAP.yaml",
                   help="localise against this map_server map (zenav map save) with mapping off")
    return p


def main(argv=None) -> int:
    """`zenav run [flags]`: 0 when the goal was reached without collision, 1 when not (or the run
    did not start), 2 on a start-up problem, named in one line on stderr."""
    args = run_parser().parse_args(argv)
    log = setup_logging(SUPERVISOR)
    try:
        setup = RunSetup.resolve(args)
    except (ZenavError, OSError) as exc:
        print(f"zenav run: {exc}", file=sys.stderr)
        return 2
    sup = Supervisor(args, log, setup)
    outcome = "error"
    try:
        if not sup.start():
            outcome = "interrupted" if sup.interrupted.is_set() else "start failed"
            return 1
        outcome = sup.watch()
    finally:
        summary = sup.finish(outcome)
    print("\n".join(summary_lines(summary, sup.out)))
    return exit_code(summary)


@dataclass(frozen=True)
class RunSetup:
    """What a run is set up with from its flags, before anything starts."""

    scenario: Scenario
    local: list[str]  # the processes started here
    remote: list[str]  # those that join from elsewhere
    out: Path  # the run folder, prepared
    listen: list[str]  # the endpoints the supervisor listens on
    bus: Bus
    rid: str  # the recording id every process of the run shares
    prior: dict | None  # the prior map localised against: {"path", "sha256"}; None when mapping

    @classmethod
    def resolve(cls, args) -> RunSetup:
        """From the flags; ZenavError or OSError on a start-up problem."""
        scenario, prior = prior_map(args, scenario_from_flags(args))
        args.viewer = resolve_viewer(args.viewer, args.no_record)
        local, remote = split_processes(args.processes)
        external = external_processes(args.external)
        local, remote = [n for n in local if n not in external], [n for n in remote if n not in external]
        name = run_id(scenario, args.drive_with, datetime.now())
        out = (args.out or Path("recordings") / name).resolve()
        prepare_folder(out, scenario)
        listen = args.listen or [f"tcp/127.0.0.1:{free_port()}"]
        bus = Bus.open(connect=args.connect, listen=listen, namespace=args.namespace, node=SUPERVISOR,
                       domain_id=args.domain_id, router=args.ros2, link=Link.from_args(args, SUPERVISOR))
        return cls(scenario, local, remote, out, listen, bus, f"{name}-{os.getpid()}", prior)


class Supervisor:
    """One run: its bus and recording, the processes started here and what the monitor hears."""

    def __init__(self, args, log, setup: RunSetup):
        self.args, self.log = args, log
        self.scenario, self.local, self.remote = setup.scenario, setup.local, setup.remote
        self.out, self.listen, self.bus, self.rid = setup.out, setup.listen, setup.bus, setup.rid
        self.prior = setup.prior
        # client mode: everyone reaches everyone through the router the supervisor connects to
        self.connect = args.connect[0] if args.client else connect_endpoint(self.listen[0])
        mark_running(self.out, self.scenario)
        self.mcap = NullMcap() if args.no_record else McapSink(self.out / "supervisor.mcap")
        self.rerun = (NullRerun() if args.no_record else
                      RerunSink(self.out / "supervisor.rrd", self.rid, layout(self.scenario.world.size_m),
                                args.viewer))
        self.monitor: Monitor | None = None
        self.stop, self.interrupted = threading.Event(), threading.Event()
        self.procs: dict[str, subprocess.Popen] = {}
        self.goal_pub = None
        self.restarts: Restarts | None = None
        self.wall0 = time.monotonic()

    def start(self) -> bool:
        """Start the local processes; once every process is ready, send the first goal. False when
        the run did not start (interrupted, a process died, or not ready in time)."""
        on_stop_signals(self.interrupted, self.stop)
        self.monitor = monitor = Monitor(RateLimitedLog(self.log))
        self.bus.subscribe("events", monitor.on_event)
        self.bus.subscribe("ground_truth/odom", monitor.on_gt, inline=True)
        self.bus.watch_alive(monitor.on_alive)
        self.goal_pub = self.bus.publisher("goal_pose")
        self.restarts = Restarts(self.procs, self._spawn,
                                 goal_resender(monitor, self.goal_pub, self.scenario, self.log), self.log)
        for name in self.local:
            self.procs[name] = self._spawn(name)
        if self.remote:
            self.log.info("waiting for %s to join from elsewhere: zenav process NAME --connect %s "
                          "--scenario %s --recording-id %s", ", ".join(self.remote), self.listen[0],
                          self.scenario.source, self.rid)
        self.log.info("run %s: %s, driving with %s, %s -> %s", self.out, self.scenario.name,
                      self.args.drive_with, "realtime" if self.args.realtime else "lockstep", self.listen[0])
        stand_in(self.bus, external_processes(self.args.external), self.args.drive_with,
                 self.scenario.sensors.lidar3d is not None, self.log, self.stop)
        if not mesh_barrier(self.bus, SUPERVISOR, self.stop, READY_TIMEOUT_S, self.log,
                            abort=self._died_at_start) or \
                not wait_for_tokens(self.bus, READY_PREFIX, set(PROCESSES), self.stop, READY_TIMEOUT_S,
                                    self.log, "not ready", abort=self._died_at_start):
            return False
        self.restarts.awaiting_ready.clear()  # the first goal goes to everyone now
        payload = goal_payload(self.scenario, 0)
        self.goal_pub.put(payload)
        self.mcap.write(f"/{self.bus.key('goal_pose')}", TOPICS["goal_pose"].msgtype, payload, tick_to_ns(0))
        self.rerun.set_tick(0)
        self.rerun.points("world/goal", goal_markers(self.scenario), radii=0.12, colors=[[0, 220, 0]])
        self.bus.watch_alive(monitor.on_ready, READY_PREFIX)
        return True

    def watch(self) -> str:
        """Until the run ends: its outcome (an end event's kind, a crash, or interrupted)."""
        goal_xy = self.scenario.goal_poses[-1][:2]
        progress = None if self.args.quiet else (
            lambda gt, now: print(progress_line(gt, goal_xy, now, self.wall0), end="", file=sys.stderr,
                                  flush=True))
        outcome = watch(self.monitor, self.restarts, self.stop, self.log, time.monotonic, progress)
        return "interrupted" if self.interrupted.is_set() else outcome

    def finish(self, outcome: str) -> dict:
        """Stop everyone, recover unfinished recordings, write and return the summary."""
        # every process, here or elsewhere, stops on this event; the local ones also get SIGINT
        self.bus.publisher("events").put(encode(messages.event("shutdown", 0, SUPERVISOR, reason=outcome),
                                                TOPICS["events"].msgtype))
        stop_all(self.procs, STOP_GRACE_S, on_kill=lambda name: self.log.error(
            "%s did not stop within %.0f s; killed", name, STOP_GRACE_S))
        print(file=sys.stderr)
        if self.remote and self.monitor is not None:
            wait_gone(self.monitor, self.remote, self.log)
        self.mcap.close()
        wall = time.monotonic() - self.wall0
        recovered = _recover_unfinished(self.out, self.log)
        cut = _cut_short(self.out, self.monitor, self.log)
        try:
            try:
                summary = summarize(self.out, self.scenario, self.args.drive_with, outcome, wall, self.rerun,
                                    self.args.namespace)
            except OSError as exc:  # the disk is full: the figures from what the supervisor heard
                self.log.error("no summary from the recordings: %s", exc)
                summary = from_monitor({"outcome": outcome, "interrupted": outcome not in END_KINDS,
                                        "wall_time_s": wall}, self.monitor, self.scenario, wall)
            summary.update(recovered_recordings=recovered, recordings_cut_short=cut, prior_map=self.prior)
            if self.args.no_record and self.monitor is not None:
                summary = from_monitor(summary, self.monitor, self.scenario, wall)
            _write_summary(self.out, summary, self.log)
        finally:
            self.rerun.close()
            self.bus.close()
        own = self.out / "supervisor.rrd"
        if cut and own.exists() and not rrd_is_complete(own):  # it too ran out of room
            own.rename(own.with_suffix(".partial.rrd"))
        return summary

    def _died_at_start(self) -> bool:
        return died_at_start(self.procs, self.restarts, self.log, time.monotonic(), self._last_log_line)

    def _last_log_line(self, name: str) -> str:
        try:
            lines = (self.out / f"{name}.log").read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return lines[-1].strip() if lines else ""

    def _spawn(self, name: str, instance: int = 0) -> subprocess.Popen:
        a = self.args
        cmd = process_command(name, self.scenario.source, self.connect, a.drive_with, str(self.out),
                              self.rid, a.namespace, a.set, instance, a.seed, a.realtime, a.no_record,
                              a.domain_id, a.ros2, a.viewer) + child_flags(a)
        if a.external:
            cmd += ["--external", a.external]
        # realtime: the sim keeps the 60 Hz clock; the processes that follow it yield the CPU to it
        nice = REALTIME_NICE if a.realtime and name != "sim" else 0
        with open(self.out / f"{name}.log", "a" if instance else "w") as logf:  # the child keeps its copy
            return start(cmd, logf, nice)


def wait_gone(monitor: Monitor, names: list[str], log) -> None:
    """Up to STOP_GRACE_S for the processes started elsewhere to leave the bus."""
    deadline = time.monotonic() + STOP_GRACE_S
    while time.monotonic() < deadline:
        with monitor.lock:
            left = set(names) & monitor.alive
        if not left:
            return
        time.sleep(0.05)
    log.warning("%s did not leave the bus within %.0f s", ", ".join(sorted(left)), STOP_GRACE_S)


def _recover_unfinished(out: Path, log) -> list[str]:
    """Give every recording a killed process left unfinished its footer back (MCAP and .rrd); one
    that cannot be mended (the disk is full) is renamed `<name>.partial` / `<name>.partial.rrd`,
    so that every recording under its own name reads."""
    fixed = []
    for path in sorted(out.glob("*.mcap")):
        if not mcap_is_complete(path):
            try:
                n = recover_mcap(path)
            except OSError as exc:
                path.rename(path.with_suffix(".partial"))
                log.error("%s was unfinished and could not be mended (%s): kept as %s", path.name,
                          exc.strerror, path.with_suffix(".partial").name)
                continue
            log.warning("%s was unfinished: recovered %d messages", path.name, n)
            fixed.append(path.name)
    for path in sorted(out.glob("*.rrd")):
        if path.name == "supervisor.rrd" or path.name.endswith(".partial.rrd"):
            continue  # ours is still open (the summary's series go into it)
        if not rrd_is_complete(path):
            if recover_rrd(path):
                log.warning("%s had no footer: recovered", path.name)
                fixed.append(path.name)
            else:
                path.rename(path.with_suffix(".partial.rrd"))
                log.error("%s had no footer and could not be mended: kept as %s", path.name,
                          path.with_suffix(".partial.rrd").name)
    return fixed


def _cut_short(out: Path, monitor: Monitor | None, log) -> list[dict]:
    """When the disk is full: each recording that stops more than a second of sim time before the
    run did, and where (its last message), logged and returned."""
    import shutil

    gt = None if monitor is None else monitor.gt
    if shutil.disk_usage(out).free >= DISK_LOW_BYTES or gt is None:
        return []
    end_s, cut = gt[0] / 1e9, []
    for path in sorted(out.glob("*.mcap")):
        if path.name == "supervisor.mcap":
            continue  # it holds the first goal, at tick 0
        last = max((log_ns for _, _, log_ns, _ in read_mcap(path)), default=0) / 1e9
        if last < end_s - 1.0:
            cut.append({"recording": path.name, "stopped_at_s": round(last, 3), "reason": "the disk is full"})
            log.error("%s stopped at t=%.2f s of the run's %.2f s: the disk is full", path.name, last, end_s)
    return cut


def _write_summary(out: Path, summary: dict, log) -> None:
    """summary.json, once and complete, or (the disk is full) the one that says "running" stays."""
    text = json.dumps(summary, indent=2)
    try:
        (out / "summary.json.tmp").write_text(text)
        (out / "summary.json.tmp").replace(out / "summary.json")
    except OSError as exc:
        (out / "summary.json.tmp").unlink(missing_ok=True)
        log.error("summary.json not written: %s", exc)
