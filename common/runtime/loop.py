"""The tick loop every process but the sim and the supervisor runs, and how a process ends.

A process supplies a `Shell` (built from the context; `on_tick(tick, inputs)` returns the messages
to publish, or yields them: each goes out as it is yielded); `run_process` does the rest. A
duplicate clock for the tick just handled means someone is still waiting: the outputs of that tick
are re-sent (not re-recorded), so one lost message never hangs the run."""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import sys
import threading
from dataclasses import dataclass, field

from zenav.common.errors import ZenavError
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.topics import TOPICS, inputs_of, marks_ticks, runs_at, subscription
from zenav.common.recording.blueprint import layout
from zenav.common.recording.live import resolve_viewer
from zenav.common.recording.sinks import HeldRerun, McapSink, NullMcap, NullRerun, RerunSink
from zenav.common.runtime.barrier import mesh_barrier
from zenav.common.runtime.bus import Bus
from zenav.common.runtime.flags import process_parser, record_stem, scenario_from_flags
from zenav.common.runtime.inbox import Inbox
from zenav.common.runtime.logs import GC_PAUSES, RateLimitedLog, setup_logging
from zenav.common.runtime.outbox import Outbox
from zenav.common.runtime.security import Link
from zenav.common.runtime.signals import stop_on_shutdown_event, stop_on_signals
from zenav.common.runtime.stand_in import external_processes
from zenav.common.scenario.params import Scenario

# [s] wall: told to stop, a process waits this long at most for each tick the run reached (_drain)
DRAIN_WAIT_S = 0.5


def run_and_exit(main) -> None:
    """`python -m zenav.processes.<name>`: run main(), print any crash, then leave with exit_process (a
    crashed process must exit, so the supervisor sees it and restarts it)."""
    import traceback

    try:
        code = main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # noqa: BLE001 - the traceback is printed, the exit code says it failed
        traceback.print_exc()
        code = 1
    exit_process(code)


def exit_process(code: int) -> None:
    """Leave a process right after its own clean-up: recordings are closed by then, and zenoh's
    callback threads must not keep a finished process alive at interpreter shutdown (seen after
    its peers died first). Also skips OMPL's harmless nanobind leak report."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


@dataclass
class Context:
    """What a shell is built from."""

    name: str
    args: argparse.Namespace
    scenario: Scenario
    bus: Bus
    rerun: object
    log: logging.Logger
    drops: RateLimitedLog
    stats: dict = field(default_factory=dict)


def open_context(name: str, doc: str, argv) -> tuple[Context, object, threading.Event]:
    """Parse flags, load the scenario, open the bus and sinks. Exits 2 with one line on bad input."""
    args = process_parser(name, doc).parse_args(argv)
    log = setup_logging(name)
    try:
        scenario = scenario_from_flags(args)
        args.viewer = resolve_viewer(args.viewer, args.no_record, log)
        args.external = tuple(external_processes(args.external))  # checked as the supervisor does
        if args.out is not None and not args.no_record:
            args.out.mkdir(parents=True, exist_ok=True)
        bus = Bus.open(args.connect, args.listen, args.namespace, node=name, domain_id=args.domain_id,
                       router=args.ros2, link=Link.from_args(args, name),
                       shared_memory=wants_shared_memory(scenario))
    except (ZenavError, OSError) as exc:
        print(f"zenav {name}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    record = args.out is not None and not args.no_record
    stem = record_stem(name, args.instance)
    mcap = McapSink(args.out / f"{stem}.mcap") if record else NullMcap()
    rerun = RerunSink(args.out / f"{stem}.rrd", args.recording_id, layout(scenario.world.size_m),
                      args.viewer) if record else NullRerun()
    ctx = Context(name, args, scenario, bus, rerun, log, RateLimitedLog(log))
    gc.callbacks.append(GC_PAUSES)
    gc.freeze()  # what start-up built (modules, the typestore, the scenario) is never garbage
    return ctx, mcap, stop_on_signals()


def wants_shared_memory(scenario: Scenario) -> bool:
    """zenoh's shared memory only where payloads are large enough to gain from it (bus.session_config):
    a 3D LiDAR's clouds, camera images."""
    return scenario.sensors.lidar3d is not None or scenario.sensors.camera is not None


def run_process(name: str, doc: str, make_shell, argv=None) -> int:
    """main() of estimator, mapper, planner and controller."""
    sys.setswitchinterval(5e-4)  # let zenoh callback threads in while the main thread computes
    ctx, mcap, stop = open_context(name, doc, argv)
    ctx.rerun = HeldRerun(ctx.rerun)  # a tick's Rerun logs go after its messages (_loop)
    inputs = inputs_of(name, ctx.args.drive_with, points=ctx.scenario.sensors.lidar3d is not None)
    realtime = ctx.args.realtime
    inbox = Inbox(name, inputs, realtime, ctx.drops, clock_waited=realtime or not marks_ticks(name, inputs))
    if not inbox.clock_waited and ctx.args.instance == 0:
        # a first instance is ready before the sim's first tick (the sim waits for everyone), so
        # it joins at 0 as the first clock would say (the planner may hear the estimate of tick 3
        # before the costmap of tick 0 that it takes then)
        inbox.start_at(0)
    try:
        shell = make_shell(ctx)
        gc.freeze()  # nor is what the shell built (MuJoCo, OMPL, the cores)
        outbox = Outbox(ctx.bus, [t for t in TOPICS if TOPICS[t].publisher == name] + ["events"], mcap)
        for topic_name in {i.topic for i in inputs}:
            ctx.bus.subscribe(topic_name, inbox.callback(topic_name),
                              subscription(name, inputs, topic_name, realtime, ctx.args.external), inline=True)
        stop_on_shutdown_event(ctx.bus, stop, ctx.log)
        if not mesh_barrier(ctx.bus, name, stop, 30.0, ctx.log):
            return 1
        _loop(name, ctx, shell, inbox, outbox, stop)
        return 0
    finally:
        ctx.stats["waits"] = inbox.wait_figures()  # lockstep: what each tick waited on, last to come
        write_stats(ctx, outbox.published if "outbox" in locals() else 0)
        mcap.close()
        ctx.rerun.close()
        ctx.bus.close()


def _loop(name, ctx, shell, inbox, outbox, stop) -> None:
    tick = None
    resent = 0
    while not stop.is_set():
        if tick is None and not ctx.args.realtime:
            tick = inbox.wait_first_tick(0.1)
            if tick is None:
                continue
            if tick > 0:
                ctx.log.info("joining the run at tick %d", tick)
        if ctx.args.realtime:
            got = inbox.take_latest(0.1)
            if got is None:
                continue
            tick, inputs = got
        else:
            while not runs_at(name, tick):
                tick += 1
            inputs = inbox.take(tick, 0.1)
            if inputs is None:
                if inbox.take_resend_request():
                    resent += outbox.resend()
                continue
        _handle(ctx, shell, inbox, outbox, tick, inputs)
        tick += 1
    if not ctx.args.realtime and tick is not None:
        _drain(name, ctx, shell, inbox, outbox, tick)
    ctx.stats["resent"] = resent


def _handle(ctx, shell, inbox, outbox, tick: int, inputs: dict) -> None:
    """One tick: the shell's outputs published, then their MCAP writes and the Rerun logs."""
    missing = inputs.pop("_missing", [])
    if missing:
        ctx.drops.drop("ticks", f"tick {tick} overtaken without {', '.join(missing)}")
        # an input of this very tick is gone: nothing sound to compute; a lagged one (published
        # before this process joined, or by a producer that died) the shell does without
        if any(i.topic in missing and i.lag == 0 and not i.latched for i in inbox.inputs):
            return
    ns = tick_to_ns(tick)
    ctx.rerun.set_tick(tick)
    ctx.rerun.hold()
    outbox.new_tick()
    try:
        for topic_name, msg in shell.on_tick(tick, inputs):
            outbox.publish(topic_name, msg, ns, defer=True)
    finally:
        # nobody waits for the tick's MCAP writes and Rerun logs: they go once its messages are out
        # (and, should the tick raise, before the crash is reported)
        outbox.record()
        ctx.rerun.release()


def _drain(name, ctx, shell, inbox, outbox, tick: int) -> None:
    """Lockstep, told to stop: the ticks the run had reached then (the newest stamp heard) that this
    process has not handled are still handled, each once its inputs are in (at most DRAIN_WAIT_S
    each). The sim waits for nobody's last outputs: the mapper, a few ticks behind it, would
    otherwise leave the run's last scans out of its recording, or not, as the shutdown happened to
    fall. Ticks the run goes on to (a process stopped alone) are not waited for."""
    drained, until = 0, inbox.newest_tick()
    while True:
        while not runs_at(name, tick):
            tick += 1
        if tick > until:
            break
        inputs = inbox.take(tick, DRAIN_WAIT_S)
        if inputs is None:
            ctx.log.info("stopping with tick %d incomplete", tick)
            break
        _handle(ctx, shell, inbox, outbox, tick, inputs)
        drained += 1
        tick += 1
    ctx.stats["drained_ticks"] = drained


def write_stats(ctx: Context, published: int) -> None:
    """<stem>.stats.json in the run folder: counters, drops per topic, GC pauses, what the shell added."""
    ctx.stats.update(published=published, dropped=ctx.drops.counts, gc_pauses=GC_PAUSES.figures(),
                     deliveries=ctx.bus.deliveries() if ctx.bus is not None else {})
    if ctx.drops.counts:
        ctx.log.warning("dropped inputs: %s", ctx.drops.counts)
    out = ctx.args.out
    if out is not None and not ctx.args.no_record:
        stem = record_stem(ctx.name, ctx.args.instance)
        path = out / f"{stem}.stats.json"
        try:
            path.write_text(json.dumps(ctx.stats, indent=2, sort_keys=True))
        except OSError as exc:  # the disk is full: the run's summary goes without them
            path.unlink(missing_ok=True)
            ctx.log.error("%s not written: %s", path.name, exc)
