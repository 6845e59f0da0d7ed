"""Liveliness: wait for peers' tokens; the start-up barrier every process passes."""

from __future__ import annotations

import threading
import time

from zenav.common.protocol.topics import PROCESSES, SUPERVISOR
from zenav.common.runtime.bus import HEALTH_PREFIX, Bus

READY_PREFIX = "ready"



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
