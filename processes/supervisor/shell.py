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
that one on goal_pose and resumes there.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from zenav.common.protocol import messages
from zenav.common.runtime.bus import Bus
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import decode, encode
from zenav.common.scenario.config import to_dict
from zenav.common.errors import CodecError, MessageRejected, ZenavError
from zenav.common.runtime.node import (READY_PREFIX, RateLimitedLog, add_common_flags, mesh_barrier,
                         on_stop_signals, scenario_from_flags, setup_logging,
                         wait_for_tokens)
from zenav.common.evaluation.summary import summarize
from zenav.common.scenario.params import builtin_names, load
from zenav.common.recording.sinks import McapSink, NullMcap, NullRerun, RerunSink, blueprint
from zenav.common.protocol.topics import PROCESSES, SUPERVISOR, TOPICS

STOP_GRACE_S = 10.0  # [s] wall a process gets to finish its recording after SIGINT
# A crashed process downstream of the sim is restarted and rejoins the run at the current tick;
# the sim owns the physics, so the run cannot outlive it.
RESTARTABLE = ("estimator", "mapper", "planner", "controller")
MAX_RESTARTS = 3
RESTART_BACKOFF_S = 0.5  # [s] before the first restart, doubling after each
# realtime only: niceness of every process but the sim, so that on a busy machine the clock's
# owner is scheduled first (a soak on 2 cores saw ticks up to 75 ms behind schedule without it)
REALTIME_NICE = 5
READY_TIMEOUT_S = 60.0


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="zenav run", description="Run a scenario end to end and record it.")
    add_common_flags(p)
    p.add_argument("--out", type=Path, default=None, help="run folder (default recordings/<run id>)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--processes", default=",".join(PROCESSES), metavar="NAME,...",
                   help="which processes to start here; the others are started elsewhere with "
                        "`zenav process NAME --connect <this run's --listen endpoint>`")
    p.add_argument("--no-record", action="store_true",
                   help="no MCAP/Rerun output; the summary comes from what the supervisor heard")
    return p


class Monitor:
    """What the supervisor learns from the bus while the run goes on (callback threads)."""

    def __init__(self, log):
        self.lock = threading.Lock()
        self.ended = threading.Event()
        self.events: list[dict] = []
        self.goal_index = 0  # the goal the robot is driving to, from the controller's waypoint events
        self.gt: tuple[int, np.ndarray] | None = None
        self.drops = RateLimitedLog(log)
        self.alive: set[str] = set()
        self.ready: set[str] = set()
        self.vanished: list[str] = []

    def on_event(self, raw: bytes) -> None:
        try:
            body = messages.event_fields(decode(raw, TOPICS["events"].msgtype))
        except (CodecError, MessageRejected) as exc:
            self.drops.drop("events", str(exc))
            return
        with self.lock:
            self.events.append(body)
            if body["kind"] == "waypoint" and isinstance(body.get("index"), int):
                self.goal_index = max(self.goal_index, body["index"])
        if body["kind"] in ("arrived", "collision", "timeout"):
            self.ended.set()

    def on_gt(self, raw: bytes) -> None:
        try:
            msg = decode(raw, TOPICS["ground_truth/odom"].msgtype)
            state = messages.odometry_state(msg)
        except (CodecError, MessageRejected) as exc:
            self.drops.drop("ground_truth/odom", str(exc))
            return
        with self.lock:
            self.gt = (messages.stamp_ns(msg), state)

    def on_ready(self, name: str, ready: bool) -> None:
        with self.lock:
            (self.ready.add if ready else self.ready.discard)(name)

    def on_alive(self, name: str, alive: bool) -> None:
        with self.lock:
            if alive:
                self.alive.add(name)
            elif name in self.alive:
                self.alive.discard(name)
                self.vanished.append(name)


def run(argv=None) -> int:
    args = run_parser().parse_args(argv)
    log = setup_logging(SUPERVISOR)
    try:
        scenario = scenario_from_flags(args)
        local = [n.strip() for n in args.processes.split(",") if n.strip()]
        unknown = sorted(set(local) - set(PROCESSES))
        if unknown:
            raise ZenavError(f"--processes: unknown {', '.join(unknown)}; expected some of "
                             f"{', '.join(PROCESSES)}")
        remote = [n for n in PROCESSES if n not in local]
        run_id = f"{datetime.now().strftime('%Y%m%d-%H%M%S')}-{scenario.name}-s{scenario.seed}-{args.drive_with}"
        out = (args.out or Path("recordings") / run_id).resolve()
        out.mkdir(parents=True, exist_ok=True)
        (out / "trajectories").mkdir(exist_ok=True)
        _clear_previous_run(out)
        (out / "scenario.json").write_text(json.dumps(to_dict(scenario), indent=2))
        listen = args.listen or [f"tcp/127.0.0.1:{free_port()}"]
        bus = Bus.open(connect=args.connect, listen=listen, namespace=args.namespace)
    except (ZenavError, OSError) as exc:
        print(f"zenav run: {exc}", file=sys.stderr)
        return 2
    rid = f"{run_id}-{os.getpid()}"
    # Until the run ends cleanly the summary says it was interrupted: a SIGKILL leaves this behind.
    (out / "summary.json").write_text(json.dumps({"outcome": "running", "interrupted": True,
                                                  "reached_goal": False, "scenario": scenario.name}))
    mcap = NullMcap() if args.no_record else McapSink(out / "supervisor.mcap")
    rerun = NullRerun() if args.no_record else RerunSink(out / "supervisor.rrd", rid, blueprint=blueprint())
    monitor = None
    stop = threading.Event()
    interrupted = threading.Event()
    procs: dict[str, subprocess.Popen] = {}
    wall0 = time.monotonic()
    outcome = "error"
    try:
        on_stop_signals(interrupted, stop)
        monitor = Monitor(log)
        bus.subscribe("events", monitor.on_event)
        bus.subscribe("ground_truth/odom", monitor.on_gt)
        bus.watch_alive(monitor.on_alive)
        goal_pub = bus.publisher("goal_pose")
        connect = listen[0].replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")
        for name in local:
            procs[name] = _spawn(name, args, scenario.source, connect, out, rid)
        if remote:
            log.info("waiting for %s to join from elsewhere: zenav process NAME --connect %s "
                     "--scenario %s --recording-id %s", ", ".join(remote), listen[0], scenario.source, rid)
        log.info("run %s: %s, driving with %s, %s -> %s", out, scenario.name, args.drive_with,
                 "realtime" if args.realtime else "lockstep", listen[0])
        if not mesh_barrier(bus, SUPERVISOR, stop, READY_TIMEOUT_S, log,
                            abort=lambda: _died_at_start(procs, log)) or \
                not _wait_ready(bus, stop, procs, log):
            outcome = "interrupted" if interrupted.is_set() else "start failed"
            return 1
        def goal_payload(index: int) -> bytes:
            return encode(messages.pose_stamped(0, *scenario.goal_poses[index]), TOPICS["goal_pose"].msgtype)

        def resend_goal() -> None:
            # a restarted planner or controller resumes at the current goal, not at the first
            with monitor.lock:
                index = monitor.goal_index
            goal_pub.put(goal_payload(index))
            if index:
                log.info("goal_pose re-sent: goal %d of %d", index + 1, len(scenario.goal_poses))

        payload = goal_payload(0)
        goal_pub.put(payload)
        mcap.write(f"/{bus.key('goal_pose')}", TOPICS["goal_pose"].msgtype, payload, tick_to_ns(0))
        rerun.set_tick(0)
        rerun.points("world/goal", [[g[0], g[1], 0.05] for g in scenario.goal_poses], radii=0.12, colors=[[0, 220, 0]])
        bus.watch_alive(monitor.on_ready, READY_PREFIX)
        outcome = _watch(args, scenario, monitor, procs, stop, wall0, log,
                         lambda name, n: _spawn(name, args, scenario.source, connect, out, rid, n),
                         resend_goal)
        if interrupted.is_set():
            outcome = "interrupted"
    finally:
        # every process, here or elsewhere, stops on this event; the local ones also get SIGINT
        bus.publisher("events").put(encode(messages.event("shutdown", 0, SUPERVISOR, reason=outcome),
                                           TOPICS["events"].msgtype))
        _stop_all(procs, log)
        if remote and monitor is not None:
            _wait_gone(monitor, remote, log)
        mcap.close()
        wall = time.monotonic() - wall0
        recovered = _recover_unfinished(out, log)
        try:
            summary = summarize(out, scenario, args.drive_with, outcome, wall, rerun)
            summary["recovered_recordings"] = recovered
            (out / "summary.json").write_text(json.dumps(summary, indent=2))
            if args.no_record and monitor is not None:
                summary = _from_monitor(summary, monitor, scenario, wall, out)
        finally:
            rerun.close()
            bus.close()
    _print_summary(summary, out)
    return 0 if summary["reached_goal"] and summary["collisions"] == 0 else 1


_LIBC = ctypes.CDLL("libc.so.6", use_errno=True)  # loaded here: no dlopen in a forked child
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child before exec: SIGINT when the supervisor dies (even by SIGKILL), so no process is
    left running and each still finishes its recording."""
    _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGINT)


def _spawn(name: str, args, scenario_path: str, connect: str, out: Path, rid: str,
           instance: int = 0) -> subprocess.Popen:
    cmd = [sys.executable, "-m", f"zenav.processes.{name}", "--scenario", scenario_path, "--connect", connect,
           "--drive-with", args.drive_with, "--out", str(out), "--recording-id", rid,
           "--namespace", args.namespace, "--instance", str(instance)]
    for item in args.set:
        cmd += ["--set", item]
    if args.seed is not None:
        cmd += ["--seed", str(args.seed)]
    if args.realtime:
        cmd.append("--realtime")
    if args.no_record:
        cmd.append("--no-record")
    # realtime: the sim keeps the 60 Hz clock; the processes that follow it yield the CPU to it
    nice = REALTIME_NICE if args.realtime and name != "sim" else 0
    with open(out / f"{name}.log", "a" if instance else "w") as logf:  # the child keeps its copy
        return _popen(cmd, logf, nice)


def _popen(cmd: list[str], logf, nice: int = 0) -> subprocess.Popen:
    # its own process group: Ctrl-C on the terminal reaches the supervisor, which stops the rest
    # headless offscreen GL for the sim's camera, chosen before mujoco is imported (a user's wins)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}

    def child() -> None:
        _die_with_parent()
        if nice:
            os.nice(nice)

    return subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT, start_new_session=True, env=env,
                            preexec_fn=child)


def _clear_previous_run(out: Path) -> None:
    """A reused --out folder: an earlier run's recordings would be read back into this summary."""
    for pattern in ("*.mcap", "*.rrd", "*.partial", "*.stats.json", "*.log", "summary.json",
                    "trajectories/*.tum"):
        for path in out.glob(pattern):
            path.unlink()


def _recover_unfinished(out: Path, log) -> list[str]:
    """Give every recording a killed process left unfinished its footer back (MCAP and .rrd)."""
    from zenav.common.recording.sinks import mcap_is_complete, recover_mcap, recover_rrd, rrd_is_complete

    fixed = []
    for path in sorted(out.glob("*.mcap")):
        if not mcap_is_complete(path):
            n = recover_mcap(path)
            log.warning("%s was unfinished: recovered %d messages", path.name, n)
            fixed.append(path.name)
    for path in sorted(out.glob("*.rrd")):
        if path.name == "supervisor.rrd" or path.name.endswith(".partial.rrd"):
            continue  # ours is still open (the summary's series go into it)
        if not rrd_is_complete(path):
            ok = recover_rrd(path)
            log.warning("%s had no footer: %s", path.name, "recovered" if ok else "could not recover")
            fixed.append(path.name)
    return fixed


def _died_at_start(procs, log) -> bool:
    dead = [n for n, p in procs.items() if p.poll() is not None]
    if dead:
        log.error("%s exited during start-up (see its .log in the run folder)", ", ".join(dead))
    return bool(dead)


def _from_monitor(summary: dict, monitor: Monitor, scenario, wall: float, out: Path) -> dict:
    """--no-record: no MCAPs to read back, so time, events and arrival come from what the supervisor heard."""
    with monitor.lock:
        events, gt = list(monitor.events), monitor.gt
    sim_time = gt[0] / 1e9 if gt else 0.0
    gx, gy, _ = scenario.goal_poses[-1]  # `arrived` is for the last goal
    collisions = [e for e in events if e["kind"] == "collision"]
    arrived = any(e["kind"] == "arrived" for e in events)
    summary.update(recorded=False, sim_time_s=sim_time, realtime_factor=sim_time / wall if wall > 0 else 0.0,
                   events=events, collisions=len(collisions),
                   collided_with=sorted({e.get("body", "?") for e in collisions}),
                   reached_goal=bool(arrived and gt is not None and
                                     np.hypot(gt[1][0] - gx, gt[1][1] - gy) <= scenario.goal_reached_m))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _wait_ready(bus: Bus, stop, procs, log) -> bool:
    return wait_for_tokens(bus, READY_PREFIX, set(PROCESSES), stop, READY_TIMEOUT_S, log, "not ready",
                           abort=lambda: _died_at_start(procs, log))


def _watch(args, scenario, monitor: Monitor, procs, stop, wall0: float, log, respawn, republish) -> str:
    """Until an end event: progress, and crashed processes restarted (bounded, with back-off); a
    restarted process gets the latched goal again once it is ready."""
    last_print = 0.0
    awaiting_ready: set[str] = set()
    restarts = {name: 0 for name in procs}
    pending: dict[str, float] = {}  # process -> wall time of its restart
    reported = 0
    while not stop.is_set():
        if monitor.ended.wait(0.02):
            with monitor.lock:
                kinds = [e["kind"] for e in monitor.events]
            for kind in ("collision", "arrived", "timeout"):
                if kind in kinds:
                    return kind
        with monitor.lock:
            vanished, reported = monitor.vanished[reported:], len(monitor.vanished)
        for name in vanished:
            log.warning("%s vanished (its liveliness token is gone)", name)
        now = time.monotonic()
        for name, p in procs.items():
            if name in pending or p.poll() is None:
                continue
            if name not in RESTARTABLE:
                log.error("%s exited (code %s): the run cannot go on without it", name, p.returncode)
                return f"{name} crashed"
            if restarts[name] >= MAX_RESTARTS:
                log.error("%s crashed %d times (last code %s): giving up", name, restarts[name] + 1,
                          p.returncode)
                return f"{name} crashed repeatedly"
            delay = RESTART_BACKOFF_S * 2 ** restarts[name]
            restarts[name] += 1
            pending[name] = now + delay
            log.warning("%s exited (code %s); restart %d/%d in %.1f s", name, p.returncode,
                        restarts[name], MAX_RESTARTS, delay)
        for name, at in list(pending.items()):
            if now >= at:
                procs[name] = respawn(name, restarts[name])
                awaiting_ready.add(name)
                del pending[name]
        with monitor.lock:
            back = awaiting_ready & monitor.ready
        if back:
            awaiting_ready -= back
            republish()
            log.info("%s rejoined; goal re-sent", ", ".join(sorted(back)))
        now = time.monotonic()
        if not args.quiet and now - last_print > 1.0 and monitor.gt is not None:
            last_print = now
            ns, s = monitor.gt
            t = ns / 1e9
            gx, gy, _ = scenario.goal_poses[-1]
            print(f"\r  t={t:6.1f} s  pos=({s[0]:5.2f}, {s[1]:5.2f})  to goal {np.hypot(gx - s[0], gy - s[1]):5.2f} m"
                  f"  {t / (now - wall0):5.1f}x real time", end="", file=sys.stderr, flush=True)
    return "interrupted"


def _wait_gone(monitor: Monitor, names: list[str], log) -> None:
    deadline = time.monotonic() + STOP_GRACE_S
    while time.monotonic() < deadline:
        with monitor.lock:
            left = set(names) & monitor.alive
        if not left:
            return
        time.sleep(0.05)
    log.warning("%s did not leave the bus within %.0f s", ", ".join(sorted(left)), STOP_GRACE_S)


def _stop_all(procs: dict, log) -> None:
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(2)  # SIGINT: each finishes its MCAP and Rerun footer
    deadline = time.monotonic() + STOP_GRACE_S
    for name, p in procs.items():
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.error("%s did not stop within %.0f s; killed", name, STOP_GRACE_S)
            p.kill()
            p.wait()
    print("", file=sys.stderr)


def _print_summary(summary: dict, out: Path) -> None:
    est = summary["estimation"]
    path = summary["path"]
    lines = [f"run folder: {out}",
             f"outcome: {summary['outcome']}   reached goal: {summary['reached_goal']}   "
             f"collisions: {summary['collisions']}   sim {summary['sim_time_s']:.1f} s in "
             f"{summary['wall_time_s']:.1f} s wall ({summary['realtime_factor']:.1f}x)"]
    lines.append(f"{'estimator':>16} {'mean pos':>9} {'rms pos':>9} {'max pos':>9} {'mean hdg':>9} {'rms hdg':>9}")
    for mode, e in est.items():
        lines.append(f"{mode:>16} {e['mean_pos_err_m']:9.4f} {e['rms_pos_err_m']:9.4f} {e['max_pos_err_m']:9.4f} "
                     f"{e['mean_heading_err_rad']:9.4f} {e['rms_heading_err_rad']:9.4f}")
    loc = summary.get("localization")
    if loc:  # what the planner and controller drove by: the estimate moved by the map correction
        lines.append(f"{'in map (drive)':>16} {loc['mean_pos_err_m']:9.4f} {loc['rms_pos_err_m']:9.4f} "
                     f"{loc['max_pos_err_m']:9.4f} {loc['mean_heading_err_rad']:9.4f} {loc['rms_heading_err_rad']:9.4f}")

    def f(v, fmt=".3f"):
        return "n/a" if v is None else format(v, fmt)

    lines.append(f"path: mean dev {f(path['mean_dev_m'])} m, max dev {f(path['max_dev_m'])} m, "
                 f"length {f(path['length_m'], '.2f')} m (planned {f(path['planned_length_m'], '.2f')} m), "
                 f"within 0.1/0.2/0.5 m {f(path['within_0_1_pct'], '.0f')}/{f(path['within_0_2_pct'], '.0f')}/"
                 f"{f(path['within_0_5_pct'], '.0f')} %, completion {f(path['completion_time_s'], '.2f')} s")
    print("\n".join(lines))


def scenarios_command(argv=None) -> int:
    """`zenav scenarios`: the built-ins, a line each; `--export-grid NAME OUT.npy|OUT.pgm` writes a
    scenario's ground-truth grid (common/scenario/world.py export_grid)."""
    from zenav.common.errors import ConfigError

    p = argparse.ArgumentParser(prog="zenav scenarios", description="List the built-in scenarios.")
    p.add_argument("--export-grid", nargs=2, metavar=("SCENARIO", "OUT"),
                   help="write the ground-truth occupancy grid (.npy bool, or .pgm image)")
    p.add_argument("--resolution", type=float, default=0.05, help="[m] cell size of the exported grid")
    args = p.parse_args(argv)
    if args.export_grid:
        from zenav.common.scenario.world import export_grid

        try:
            grid = export_grid(load(args.export_grid[0]), args.export_grid[1], args.resolution)
        except (ConfigError, OSError) as exc:
            print(f"zenav scenarios: {exc}", file=sys.stderr)
            return 2
        print(f"{args.export_grid[1]}: {grid.shape[1]} x {grid.shape[0]} cells of {args.resolution} m, "
              f"{int(grid.sum())} occupied")
        return 0
    for name in builtin_names():
        try:
            s = load(name)
            print(f"{name:<14} {s.description}")
        except ConfigError as exc:
            print(f"{name:<14} INVALID: {exc}")
    return 0


def process_command(argv) -> int:
    """`zenav process NAME [flags]`: one process of the pipeline, e.g. on another host."""
    if not argv or argv[0] not in PROCESSES:
        print(f"zenav process: expected one of {', '.join(PROCESSES)}", file=sys.stderr)
        return 2
    import importlib

    return importlib.import_module(f"zenav.processes.{argv[0]}.shell").main(argv[1:])


USAGE = """usage: zenav COMMAND [flags]
  run        run a scenario end to end and record it (zenav run --help)
  scenarios  list the built-in scenarios
  process    run one process of the pipeline: zenav process NAME --connect tcp/HOST:PORT
  compare    the study's comparison of the three estimators, as a report
  replay     feed a recording to the processes again and compare what they publish
  diff       two runs' summaries and per-topic divergence side by side
  bench      the benchmark: real-time factor, latencies, per-operation costs"""

# commands that live in their own module, imported only when used: name -> "module:function(argv)"
TOOL_COMMANDS = {"compare": "zenav.processes.tools.compare:main", "replay": "zenav.processes.tools.replay:main",
                 "diff": "zenav.processes.tools.replay:diff_main", "bench": "zenav.processes.tools.bench:main"}


def cli(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    commands = {"run": run, "scenarios": scenarios_command, "process": process_command}
    if command in TOOL_COMMANDS:
        import importlib

        module, function = TOOL_COMMANDS[command].split(":")
        return getattr(importlib.import_module(module), function)(rest)
    if command not in commands:
        print(f"zenav: unknown command {command!r}\n{USAGE}", file=sys.stderr)
        return 2
    return commands[command](rest)


def main(argv=None) -> int:
    return run(argv)

