"""Ways a process is told to stop: SIGINT/SIGTERM, and the supervisor's shutdown event."""

from __future__ import annotations

import signal
import threading

from zenav.common.errors import CodecError, MessageRejected
from zenav.common.protocol import messages
from zenav.common.protocol.codec import decode
from zenav.common.protocol.topics import SUPERVISOR, TOPICS
from zenav.common.runtime.bus import Bus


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
    # a process started from a thread that blocks them (a Ray worker's task thread) inherits the
    # block: a stop, and the SIGINT a dead parent sends (spawn.die_with_parent), would then stay
    # pending for ever and the process outlive its run
    signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))


def stop_on_signals() -> threading.Event:
    stop = threading.Event()
    on_stop_signals(stop)
    return stop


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
