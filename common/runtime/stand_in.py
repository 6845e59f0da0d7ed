"""Processes a ROS 2 node takes the place of: `zenav run --external controller`.

zenav starts an external process nowhere; a ROS 2 node on rmw_zenoh does its job, e.g. a controller
that publishes cmd_vel. Once the ROS 2 graph shows a publisher (with zenav's type and type hash) of
every topic the run's own processes wait for from the external ones, the supervisor declares the
external processes' health and ready tokens on their behalf, so that the start-up barrier passes;
from then on the lockstep schedule waits for the external node's messages as for zenav's own.
"""

from __future__ import annotations

import threading

from zenav.common.errors import ZenavError
from zenav.common.protocol import ros2
from zenav.common.protocol.topics import PROCESSES, TOPICS, inputs_of
from zenav.common.runtime.barrier import READY_PREFIX
from zenav.common.runtime.bus import Bus

# the sim owns the clock and the physics: a ROS 2 node cannot stand in for it
REPLACEABLE = tuple(p for p in PROCESSES if p != "sim")


def external_processes(names: str | None) -> list[str]:
    """--external a,b: the processes ROS 2 nodes stand in for; ZenavError on an unknown name."""
    out = [n.strip() for n in (names or "").split(",") if n.strip()]
    unknown = sorted(set(out) - set(REPLACEABLE))
    if unknown:
        raise ZenavError(f"--external: unknown {', '.join(unknown)}; expected some of {', '.join(REPLACEABLE)}")
    return out


def awaited_topics(external: list[str], drive_with: str, points: bool) -> set[str]:
    """The topics zenav's own processes wait for (their lockstep schedule) that an external one publishes."""
    own = [p for p in PROCESSES if p not in external]
    return {i.topic for p in own for i in inputs_of(p, drive_with, points)
            if TOPICS[i.topic].publisher in external}


def stand_in(bus: Bus, external: list[str], drive_with: str, points: bool, log,
             stop: threading.Event) -> None:
    """Declare every external process's health and ready tokens once a ROS 2 publisher of each
    awaited topic is in the graph (at once when none is awaited). Returns at once; a thread waits."""
    if not external:
        return
    awaited = awaited_topics(external, drive_with, points)
    wanted = {ros2.qualified_name(bus.namespace, t): t for t in awaited}
    seen: set[str] = set()
    found = threading.Event()

    def on_token(fields: dict, alive: bool) -> None:
        name = wanted.get(fields.get("topic", ""))
        if (alive and name is not None and fields["kind"] == ros2.PUBLISHER
                and fields["type_hash"] == ros2.type_hash(TOPICS[name].msgtype)):
            seen.add(name)
            if seen >= awaited:
                found.set()

    def declare() -> None:
        while not found.wait(0.05):
            if stop.is_set():
                return
        log.info("ROS 2 publishers of %s seen: %s stood in for", ", ".join(sorted(awaited)) or "nothing",
                 ", ".join(external))
        for name in external:
            bus.declare_alive(name)
            bus.declare_alive(name, READY_PREFIX)

    log.info("waiting for ROS 2 nodes in place of %s to publish %s", ", ".join(external),
             ", ".join(sorted(wanted)) or "anything")
    if not awaited:
        found.set()
    bus.watch_graph(on_token)
    threading.Thread(target=declare, name="stand-in", daemon=True).start()
