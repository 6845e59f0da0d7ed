"""The thin shell every process shares: flags, the bus, the tick inbox, the recording outbox, signals.

A process supplies a `Shell` (build it from the context, `on_tick(tick, inputs)` returns the
messages to publish, or yields them: each goes out as it is yielded); `run_process` does the rest:
- callbacks decode and enqueue only; garbage is counted, logged (rate-limited) and dropped;
- the main thread handles ticks in order, each once it holds every input the schedule says is due
  (lockstep), or on each clock with the newest inputs (realtime);
- every published payload goes byte for byte into the process's MCAP; the shell logs to Rerun;
- a duplicate clock for the tick just handled means someone is still waiting: the outputs of that
  tick are re-sent (not re-recorded), so one lost message never hangs the run.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from zenav.common.protocol import codec, messages
from zenav.common.runtime.bus import HEALTH_PREFIX, Bus
from zenav.common.protocol.clock import ns_to_tick, tick_to_ns
from zenav.common.protocol.codec import decode, encode
from zenav.common.errors import CodecError, MessageRejected, ZenavError
from zenav.common.scenario.params import Scenario, load
from zenav.common.recording.sinks import McapSink, NullMcap, NullRerun, RerunSink
from zenav.common.protocol.topics import (DEFAULT_NAMESPACE, ESTIMATE_MODES, PROCESSES, SUPERVISOR, TOPICS, Input,
                           due_inputs, inputs_of, runs_at)

READY_PREFIX = "ready"
FUTURE_WINDOW_TICKS = 600  # a stamp this far ahead of the tick being handled is bogus
GIVE_UP_AFTER_S = 5.0  # [s] wall: an overtaken tick is handled without what is still missing
# a payload longer than this that repeats the previous one but for its stamp is not decoded again
REPEAT_MIN_BYTES = 256


def run_and_exit(main) -> None:
    """`python -m processes.<name>`: run main(), print any crash, then leave with exit_process (a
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


def parse_set(items: list[str]) -> dict[str, object]:
    """--set a.b=VALUE: VALUE parsed as TOML (1.5, true, "x", [1, 2]) else kept as a string."""
    import tomllib

    out: dict[str, object] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ZenavError(f"--set {item!r}: expected KEY=VALUE, e.g. ekf.q_xy_m2ps=1e-3")
        try:
            out[key] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = raw
    return out


def add_common_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="default", help="built-in name or path to a .toml")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario parameter, e.g. --set controller.cruise_speed_mps=0.5")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--drive-with", choices=ESTIMATE_MODES, default="ekf",
                   help="which estimate feeds the mapper, planner and controller")
    p.add_argument("--realtime", action="store_true", help="pace to the wall clock, nobody waits")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (default: an ephemeral loopback port)")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="robot namespace, the key prefix")


def process_parser(name: str, doc: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"zenav process {name}", description=doc.split("\n")[0])
    add_common_flags(p)
    p.add_argument("--out", type=Path, default=None, help="run folder for this process's recording")
    p.add_argument("--recording-id", default="zenav", help="the run's shared Rerun recording id")
    p.add_argument("--no-record", action="store_true", help="write no MCAP/Rerun output")
    p.add_argument("--instance", type=int, default=0,
                   help="restart count: instance N > 0 records to <name>.N.mcap/.rrd")
    return p


def record_stem(name: str, instance: int) -> str:
    return name if instance == 0 else f"{name}.{instance}"


class RateLimitedLog:
    """Per-message problems: count every one, print at most one line per key per `every_s`."""

    def __init__(self, log: logging.Logger, every_s: float = 2.0):
        self.log, self.every_s = log, every_s
        self.counts: dict[str, int] = {}
        self._last: dict[str, float] = {}

    def drop(self, key: str, reason: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.monotonic()
        if now - self._last.get(key, -1e9) >= self.every_s:
            self._last[key] = now
            self.log.warning("dropped %s (%d so far): %s", key, self.counts[key], reason)


def setup_logging(name: str) -> logging.Logger:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format=f"%(asctime)s {name:>10} %(levelname)s %(message)s", datefmt="%H:%M:%S")
    return logging.getLogger(name)


def on_stop_signals(*events: threading.Event) -> None:
    """SIGINT/SIGTERM set the events. Not from the handler itself: it runs in the main thread, maybe
    while that thread holds an event's lock (inside wait or set), and a second signal re-enters it;
    Event.set there deadlocked. A thread of its own sets them, once."""
    fired: list[int] = []

    def handler(signum, frame):
        fired.append(signum)
        if len(fired) == 1:
            threading.Thread(target=lambda: [e.set() for e in events], daemon=True).start()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def stop_on_signals() -> threading.Event:
    stop = threading.Event()
    on_stop_signals(stop)
    return stop


class Inbox:
    """Holds decoded inputs by the tick that consumes them; thread-safe, fed by zenoh callbacks."""

    def __init__(self, process: str, inputs: list[Input], realtime: bool, drops: RateLimitedLog):
        self.process, self.inputs, self.realtime, self.drops = process, inputs, realtime, drops
        self._by_topic: dict[str, list[Input]] = {}
        for i in inputs:
            self._by_topic.setdefault(i.topic, []).append(i)
        self._cv = threading.Condition()
        self._held: dict[tuple[str, int], object] = {}
        self._latched: dict[str, object] = {}
        self._latest: dict[str, tuple[int, object]] = {}
        self.first_tick: int | None = None  # the tick this process joined at (its first clock)
        self._newest_clock = -1
        self._waiting_since: tuple[int, float] = (-1, 0.0)
        self.next_tick = 0  # every tick below this one is handled
        self.last_handled = -1
        self._resend = False
        self._want: tuple | None = None  # (tick, names, latched names) take() waits for

    def callback(self, topic_name: str):
        msgtype = TOPICS[topic_name].msgtype
        specs = self._by_topic[topic_name]
        # the plan and the costmap come again and again with only the stamp changed: such a
        # payload is not decoded (nor checked) again, the previous message is re-stamped
        repeats = topic_name != "clock"
        last: list = [None, None]  # payload after the stamp, and its message

        def on_payload(raw: bytes) -> None:
            peeked = codec.peek_stamp_ns(raw)
            if peeked is not None and not self._wanted(topic_name, specs, ns_to_tick(peeked)):
                return  # lockstep: a tick this process does not handle (mapper, planner: 5 in 6)
            cacheable = repeats and peeked is not None and len(raw) > REPEAT_MIN_BYTES
            try:
                if cacheable and raw[12:] == last[0]:
                    msg = messages.restamped(last[1], peeked)
                else:
                    msg = decode(raw, msgtype)
                    bad = messages.non_finite_field(msg, msgtype)
                    if bad:
                        self.drops.drop(topic_name, f"non-finite {bad}")
                        return
                    if cacheable:
                        last[0], last[1] = raw[12:], msg
                tick = ns_to_tick(messages.stamp_ns(msg))
            except (CodecError, MessageRejected, AttributeError, TypeError) as exc:
                self.drops.drop(topic_name, str(exc))
                return
            self._store(topic_name, specs, tick, msg)

        return on_payload

    def _wanted(self, topic_name: str, specs: list[Input], tick: int) -> bool:
        """False only for a lockstep input, on its schedule, that no tick still to be handled takes
        (read without the lock: next_tick only grows, so a stale value only keeps more)."""
        if self.realtime or topic_name == "clock" or specs[0].latched or not TOPICS[topic_name].due(tick):
            return True  # off-schedule stamps go on to be counted as drops
        if self.first_tick is not None and tick > self.next_tick + FUTURE_WINDOW_TICKS:
            return True  # bogus: counted as a drop once decoded
        return any(self._takes(tick + s.lag) for s in specs)

    def _takes(self, k: int) -> bool:
        """Tick k is one this process handles and has not handled yet (it may not have joined)."""
        return (self.first_tick is None or k >= self.next_tick) and runs_at(self.process, k)

    def _store(self, topic_name: str, specs: list[Input], tick: int, msg) -> None:
        with self._cv:
            if specs[0].latched:
                self._latched[topic_name] = msg
                self._cv.notify_all()  # rare (goals); and take_latest waits on it too
                return
            if self.realtime:
                if tick >= self._latest.get(topic_name, (-1,))[0]:
                    self._latest[topic_name] = (tick, msg)
                    self._cv.notify_all()
                return
            if not TOPICS[topic_name].due(tick):
                self.drops.drop(topic_name, f"stamp of tick {tick} is off its schedule")
                return
            joined = False
            if self.first_tick is None and topic_name == "clock":
                # the first clock fixes where this process joins the run: 0 at a fresh start, the
                # current tick after a restart (the sim re-sends the tick it is waiting on)
                self.first_tick = self.next_tick = tick
                joined = True
            base = self.next_tick if self.first_tick is not None else tick
            if tick > base + FUTURE_WINDOW_TICKS:
                self.drops.drop(topic_name, f"stamp of tick {tick} is from the future (handling {base})")
                return
            repeated = topic_name == "clock" and tick <= self._newest_clock
            if topic_name == "clock":
                self._newest_clock = max(self._newest_clock, tick)
            if repeated and self.last_handled >= 0:
                # the sim re-sent a tick: someone is still waiting, maybe on our last output (a
                # lagged one too); re-sending it is harmless, receivers keep the first copy
                self._resend = True
            for spec in specs:
                k = tick + spec.lag
                if self._takes(k):
                    # first valid message wins: a re-send is identical, a late forgery is ignored
                    self._held.setdefault((topic_name, k), msg)
            # the main thread is woken only when the tick it waits for is complete (or it waits to
            # join): not once per input, each wake-up costs a GIL hand-over
            if joined or self._complete(self._want):
                self._cv.notify_all()

    def _complete(self, want) -> bool:
        """Every input of want = (tick, scheduled names, latched names) held (call with the lock)."""
        if want is None:
            return False
        tick, needed, latched = want
        return all((n, tick) in self._held for n in needed) and all(n in self._latched for n in latched)

    def wait_first_tick(self, timeout_s: float) -> int | None:
        with self._cv:
            self._cv.wait_for(lambda: self.first_tick is not None, timeout_s)
            return self.first_tick

    def take(self, tick: int, timeout_s: float) -> dict | None:
        """The inputs of `tick` once all are held (lockstep), else None after `timeout_s`.

        When the sim has already moved past `tick` (it gave up waiting, so a producer died) and the
        inputs have been incomplete for GIVE_UP_AFTER_S, the tick is handed over with what is held
        and the missing names under "_missing": a dead producer never stalls its consumers.
        """
        needed = due_inputs(self.inputs, tick, since=self.first_tick or 0)
        latched = [i.topic for i in self.inputs if i.latched]
        with self._cv:
            if self._waiting_since[0] != tick:
                self._waiting_since = (tick, time.monotonic())
            want = self._want = (tick, needed, latched)
            ready = self._cv.wait_for(lambda: self._complete(want), timeout_s)
            self._want = None
            missing = []
            if not ready:
                overtaken = self._newest_clock > tick
                if not overtaken or time.monotonic() - self._waiting_since[1] < GIVE_UP_AFTER_S:
                    return None
                missing = [n for n in needed if (n, tick) not in self._held]
                missing += [n for n in latched if n not in self._latched]
            out = {n: self._held.pop((n, tick)) for n in needed if (n, tick) in self._held}
            out.update({n: self._latched[n] for n in latched if n in self._latched})
            if missing:
                out["_missing"] = missing
            for key in [k for k in self._held if k[1] <= tick]:
                del self._held[key]
            self.last_handled = tick
            self.next_tick = tick + 1
            return out

    def take_latest(self, timeout_s: float) -> tuple[int, dict] | None:
        """Realtime: on a clock newer than the last handled, at a tick this process runs at, the
        newest of every input held, once every unlagged input has come at least once (a lagged
        one the shell does without, as after a lockstep restart)."""
        needed = [i for i in self.inputs if i.lag == 0 or i.latched]

        def ready() -> bool:
            tick = self._latest.get("clock", (-1,))[0]
            return (tick > self.last_handled and runs_at(self.process, tick)
                    and all(i.topic in (self._latched if i.latched else self._latest) for i in needed))

        with self._cv:
            if not self._cv.wait_for(ready, timeout_s):
                return None
            tick = self._latest["clock"][0]
            out = {n: m for n, (_, m) in self._latest.items()}
            out.update(self._latched)
            self.last_handled = tick
            return tick, out

    def take_resend_request(self) -> bool:
        with self._cv:
            resend, self._resend = self._resend, False
            return resend


class Outbox:
    """Publishes encoded messages and records the very same bytes into the process's MCAP."""

    def __init__(self, bus: Bus, topic_names: list[str], mcap):
        self.bus, self.mcap = bus, mcap
        self._pubs = {n: bus.publisher(n) for n in topic_names}
        self._last: list[tuple[object, bytes]] = []
        self._unrecorded: list[tuple[str, str, bytes, int]] = []
        self.published = 0

    def publish(self, topic_name: str, msg, ns: int, defer: bool = False) -> bytes:
        """Encode, put, and record the bytes; `defer`: record them at the next record() instead,
        so that a tick's messages are all out before its MCAP writes (which nobody waits for)."""
        msgtype = TOPICS[topic_name].msgtype
        raw = encode(msg, msgtype)
        pub = self._pubs[topic_name]
        pub.put(raw)
        self._last.append((pub, raw))
        self._unrecorded.append(("/" + self.bus.key(topic_name), msgtype, raw, ns))
        self.published += 1
        if not defer:
            self.record()
        return raw

    def record(self) -> None:
        """Write what was published since the last record() into the MCAP, in publishing order."""
        for channel, msgtype, raw, ns in self._unrecorded:
            self.mcap.write(channel, msgtype, raw, ns)
        self._unrecorded.clear()

    def new_tick(self) -> None:
        self._last = []

    def resend(self) -> int:
        for pub, raw in self._last:
            pub.put(raw)
        return len(self._last)


def stop_on_shutdown_event(bus: Bus, stop: threading.Event, log) -> None:
    """The supervisor's `shutdown` event stops a process wherever it runs (other hosts too)."""

    def on_event(raw: bytes) -> None:
        try:
            body = messages.event_fields(decode(raw, TOPICS["events"].msgtype))
        except (CodecError, MessageRejected):
            return  # garbage here is not ours to count: the supervisor does
        if body["kind"] == "shutdown" and body.get("source") == SUPERVISOR:
            log.info("shutdown requested by the supervisor (%s)", body.get("reason", ""))
            stop.set()

    bus.subscribe("events", on_event)


def wait_for_tokens(bus: Bus, prefix: str, expected: set[str], stop: threading.Event,
                    timeout_s: float, log, what: str, abort=lambda: False, also=lambda: True,
                    also_missing: str = "") -> bool:
    """True once every name in `expected` holds a liveliness token `<ns>/<prefix>/<name>` and
    `also()` holds; False (logged as "<what> after N s: <missing>") on `stop`, on `abort()` or
    after timeout_s."""
    seen: set[str] = set()
    cv = threading.Condition()

    def on_token(name: str, alive: bool) -> None:
        with cv:
            (seen.add if alive else seen.discard)(name)
            cv.notify_all()

    bus.watch_alive(on_token, prefix)
    deadline = time.monotonic() + timeout_s
    with cv:
        while not (expected <= seen and also()):
            if abort():
                return False
            if stop.is_set() or time.monotonic() > deadline:
                missing = ", ".join(sorted(expected - seen)) or also_missing
                log.error("%s after %.0f s: %s", what, timeout_s, missing)
                return False
            cv.wait(0.01)
    return True


def mesh_barrier(bus: Bus, name: str, stop: threading.Event, timeout_s: float, log,
                 abort=lambda: False) -> bool:
    """Declare health/<name>, wait until this process sees every process's health token (so a direct
    link to each exists and their subscribers are known), then declare ready/<name>. Gives up on
    `stop`, on `abort()` (e.g. a child died) or after timeout_s."""
    bus.declare_alive(name)
    if not wait_for_tokens(bus, HEALTH_PREFIX, set(PROCESSES) | {SUPERVISOR}, stop, timeout_s, log,
                           "peers missing", abort=abort):
        return False
    bus.declare_alive(name, READY_PREFIX)
    return True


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


def scenario_from_flags(args: argparse.Namespace) -> Scenario:
    """The scenario named by --scenario with --set and --seed applied (ConfigError when wrong)."""
    overrides = parse_set(args.set)
    if args.seed is not None:
        overrides["seed"] = args.seed
    return load(args.scenario, overrides)


def open_context(name: str, doc: str, argv) -> tuple[Context, object, threading.Event]:
    """Parse flags, load the scenario, open the bus and sinks. Exits 2 with one line on bad input."""
    args = process_parser(name, doc).parse_args(argv)
    log = setup_logging(name)
    try:
        scenario = scenario_from_flags(args)
        if args.out is not None and not args.no_record:
            args.out.mkdir(parents=True, exist_ok=True)
        bus = Bus.open(args.connect, args.listen, args.namespace)
    except (ZenavError, OSError) as exc:
        print(f"zenav {name}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    record = args.out is not None and not args.no_record
    stem = record_stem(name, args.instance)
    mcap = McapSink(args.out / f"{stem}.mcap") if record else NullMcap()
    rerun = RerunSink(args.out / f"{stem}.rrd", args.recording_id) if record else NullRerun()
    ctx = Context(name, args, scenario, bus, rerun, log, RateLimitedLog(log))
    gc.callbacks.append(GC_PAUSES)
    gc.freeze()  # what start-up built (modules, the typestore, the scenario) is never garbage
    return ctx, mcap, stop_on_signals()


def run_process(name: str, doc: str, make_shell, argv=None) -> int:
    """main() of estimator, mapper, planner and controller."""
    sys.setswitchinterval(5e-4)  # let zenoh callback threads in while the main thread computes
    ctx, mcap, stop = open_context(name, doc, argv)
    inputs = inputs_of(name, ctx.args.drive_with, points=ctx.scenario.sensors.lidar3d is not None)
    inbox = Inbox(name, inputs, ctx.args.realtime, ctx.drops)
    try:
        shell = make_shell(ctx)
        gc.freeze()  # nor is what the shell built (MuJoCo, OMPL, the cores)
        outbox = Outbox(ctx.bus, [t for t in TOPICS if TOPICS[t].publisher == name] + ["events"], mcap)
        for topic_name in {i.topic for i in inputs}:
            ctx.bus.subscribe(topic_name, inbox.callback(topic_name))
        stop_on_shutdown_event(ctx.bus, stop, ctx.log)
        if not mesh_barrier(ctx.bus, name, stop, 30.0, ctx.log):
            return 1
        _loop(name, ctx, shell, inbox, outbox, stop)
        return 0
    finally:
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
        missing = inputs.pop("_missing", [])
        if missing:
            ctx.drops.drop("ticks", f"tick {tick} overtaken without {', '.join(missing)}")
            # an input of this very tick is gone: nothing sound to compute; a lagged one (published
            # before this process joined, or by a producer that died) the shell does without
            if any(i.topic in missing and i.lag == 0 and not i.latched for i in inbox.inputs):
                tick += 1
                continue
        ns = tick_to_ns(tick)
        ctx.rerun.set_tick(tick)
        outbox.new_tick()
        for topic_name, msg in shell.on_tick(tick, inputs):
            outbox.publish(topic_name, msg, ns, defer=True)
        outbox.record()
        tick += 1
    ctx.stats["resent"] = resent


class GcPauses:
    """The garbage collector's pauses in this process (gc.callbacks): how many, the longest, and
    how many over 10 ms, so a late tick can be told from a collection."""

    def __init__(self):
        self.started: float | None = None
        self.count, self.over_10ms, self.max_s, self.total_s = 0, 0, 0.0, 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start":
            self.started = time.perf_counter()
        elif self.started is not None:
            d = time.perf_counter() - self.started
            self.count += 1
            self.over_10ms += int(d > 0.010)
            self.max_s, self.total_s = max(self.max_s, d), self.total_s + d

    def figures(self) -> dict:
        return {"collections": self.count, "over_10ms": self.over_10ms, "max_ms": 1e3 * self.max_s,
                "total_ms": 1e3 * self.total_s}


GC_PAUSES = GcPauses()


def write_stats(ctx: Context, published: int) -> None:
    """<stem>.stats.json in the run folder: counters, drops per topic, GC pauses, what the shell added."""
    ctx.stats.update(published=published, dropped=ctx.drops.counts, gc_pauses=GC_PAUSES.figures())
    if ctx.drops.counts:
        ctx.log.warning("dropped inputs: %s", ctx.drops.counts)
    out = ctx.args.out
    if out is not None and not ctx.args.no_record:
        stem = record_stem(ctx.name, ctx.args.instance)
        (out / f"{stem}.stats.json").write_text(json.dumps(ctx.stats, indent=2, sort_keys=True))


__all__ = ["Context", "Inbox", "Outbox", "run_process", "open_context", "mesh_barrier", "HEALTH_PREFIX"]
