"""The zenoh bus: one session per process, peer mode, no multicast scouting, explicit endpoints.

The supervisor listens on one loopback port and hands it to the processes it starts (`--connect`);
each process also listens on an ephemeral port of the same host so gossip can link peers directly
(one hop, not two through the supervisor). Runs are isolated because nobody scouts by multicast.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable

import zenoh

from zenav.common.errors import BusError
from zenav.common.protocol.topics import DEFAULT_NAMESPACE, topic

HEALTH_PREFIX = "health"


def session_config(connect: Iterable[str] = (), listen: Iterable[str] = ()) -> zenoh.Config:
    connect, listen = list(connect), list(listen)
    if not listen:
        host = _host_of(connect[0]) if connect else "127.0.0.1"
        listen = [f"tcp/{host}:0"]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    return conf


def _host_of(endpoint: str) -> str:
    # tcp/127.0.0.1:7447 -> 127.0.0.1 ; tcp/[::1]:7447 -> [::1]
    addr = endpoint.split("/", 1)[-1]
    return addr.rsplit(":", 1)[0]


class Bus:
    """A zenoh session keyed by robot namespace. Publishers block rather than drop (lockstep needs all)."""

    def __init__(self, session: zenoh.Session, namespace: str = DEFAULT_NAMESPACE):
        self.session = session
        self.namespace = namespace
        self._keep: list = []  # subscribers are undeclared when garbage-collected

    @classmethod
    def open(cls, connect: Iterable[str] = (), listen: Iterable[str] = (),
             namespace: str = DEFAULT_NAMESPACE, connect_timeout_s: float = 5.0) -> Bus:
        connect = list(connect)
        try:
            session = zenoh.open(session_config(connect, listen))
        except zenoh.ZError as exc:
            raise BusError(f"cannot open zenoh session (listen {list(listen) or 'ephemeral'}): {exc}; "
                           "pick a free port or another --listen endpoint") from exc
        bus = cls(session, namespace)
        if connect and not bus._wait_for_any_peer(connect_timeout_s):
            session.close()
            raise BusError(f"no zenoh peer answered at {', '.join(connect)} within {connect_timeout_s:g} s; "
                           "is the supervisor (zenav run) listening there?")
        return bus

    def _wait_for_any_peer(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if list(self.session.info.peers_zid()) or list(self.session.info.routers_zid()):
                return True
            time.sleep(0.01)
        return False

    def key(self, topic_name: str) -> str:
        return f"{self.namespace}/{topic_name}"

    def publisher(self, topic_name: str):
        topic(topic_name)  # unknown names fail here, not silently on the wire
        return self.session.declare_publisher(
            self.key(topic_name), congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME, express=True)

    def subscribe(self, topic_name: str, callback: Callable[[bytes], None]) -> None:
        """Call `callback(payload_bytes)` on zenoh's thread for every sample on the topic."""
        topic(topic_name)
        sub = self.session.declare_subscriber(self.key(topic_name),
                                              lambda sample: callback(sample.payload.to_bytes()))
        self._keep.append(sub)

    def declare_alive(self, process: str, prefix: str = HEALTH_PREFIX):
        """Liveliness token `<ns>/<prefix>/<process>`: it vanishes when the process dies or closes."""
        token = self.session.liveliness().declare_token(f"{self.namespace}/{prefix}/{process}")
        self._keep.append(token)
        return token

    def watch_alive(self, callback: Callable[[str, bool], None], prefix: str = HEALTH_PREFIX) -> None:
        """`callback(process, alive)` for every token appearing (True) or vanishing (False)."""
        prefix = f"{self.namespace}/{prefix}/"

        def on_sample(sample):
            name = str(sample.key_expr)[len(prefix):]
            callback(name, sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(prefix + "*", on_sample, history=True)
        self._keep.append(sub)

    def close(self) -> None:
        self._keep.clear()
        self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def wait_until_matched(publishers, timeout_s: float) -> bool:
    """True once every publisher has a matching subscriber (a put before that is lost)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(p.matching_status.matching for p in publishers):
            return True
        time.sleep(0.001)
    return False
