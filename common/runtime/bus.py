"""The zenoh bus: one session per process, peer mode, no multicast scouting, explicit endpoints.

The supervisor listens on one loopback port and hands it to the processes it starts (`--connect`);
each process also listens on an ephemeral port of the same host so gossip can link peers directly
(one hop, not two through the supervisor). Runs are isolated because nobody scouts by multicast;
`--ros2 ENDPOINT` links them to an rmw_zenoh router as well.

On the wire the bus speaks ROS 2 as rmw_zenoh does (ros2/rmw_zenoh docs/design.md; the formats are
in common/protocol/ros2.py): data on `<domain>/<namespace>/<topic>/<DDS type>/<type hash>`, every
sample with rmw_zenoh's attachment, and, for a bus opened as a node, liveliness tokens for the node
and each of its publishers and subscriptions. zenav's own health tokens stay beside them.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Iterable

import zenoh

from zenav.common.errors import BusError, ConfigError
from zenav.common.protocol import ros2
from zenav.common.protocol.clock import ns_to_tick
from zenav.common.protocol.codec import attachment, peek_stamp_ns
from zenav.common.protocol.topics import DEFAULT_NAMESPACE, Substream, substreams, topic

HEALTH_PREFIX = "health"
# zenoh's async runtimes (rx, tx, acc, net, app: six worker threads) handed over to one
# (zenoh-runtime's RON syntax). On the 2-core build machine a delivery cost the receiver ~107
# instead of ~140 us of CPU, and with the inboxes' callbacks inline on that thread lockstep ran
# 9-16 % faster; with tx kept apart, most of that gain was lost (docs/benchmarks.md). Not for a
# router: a forward that waits for room in a send queue then waits for its own thread, and a
# burst reached the far client a few samples at a time (tests/integration/test_router.py).
ONE_RUNTIME = "(rx: (handover: app), acc: (handover: app), tx: (handover: app), net: (handover: app))"
RUNTIME_ENV = "ZENOH_RUNTIME"


def session_config(connect: Iterable[str] = (), listen: Iterable[str] = (), link=None,
                   shared_memory: bool = False) -> zenoh.Config:
    """`link`: common/runtime/security.py's Link (TLS, access control, client mode), or None.
    `shared_memory`: zenoh's shared-memory transport between local peers (its default is on). Off
    unless asked: it maps ~17 MB per peer it talks to for payloads over 3 KiB, and pays only from
    a few hundred kB (a 600 kB round trip 0.35 ms against 1.1 ms; the 66 kB costmap 64 against 107
    us): a 3D LiDAR's clouds or camera images, not the default robot's scans and maps."""
    connect, listen = list(connect), list(listen)
    if not listen:
        host = _host_of(connect[0]) if connect else "127.0.0.1"
        listen = [f"tcp/{host}:0"]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(shared_memory))
    if link is not None:
        link.apply(conf, connect, listen)
    return conf


def _host_of(endpoint: str) -> str:
    # tcp/127.0.0.1:7447 -> 127.0.0.1 ; tcp/[::1]:7447 -> [::1]
    addr = endpoint.split("/", 1)[-1]
    return addr.rsplit(":", 1)[0]


_OPEN_LOCK = threading.Lock()  # the environment is the process's: two opens at once must not interleave


def _zenoh_open(conf: zenoh.Config, one_runtime: bool) -> zenoh.Session:
    """zenoh.open with this process's runtimes. zenoh reads ZENOH_RUNTIME once, when the process's
    first session opens; ours is set for that call only, so the processes this one starts choose
    their own. A user's own value is kept; an empty one, which makes zenoh panic, is not."""
    with _OPEN_LOCK:
        own = os.environ.get(RUNTIME_ENV)
        if not own:
            if one_runtime:
                os.environ[RUNTIME_ENV] = ONE_RUNTIME
            else:
                os.environ.pop(RUNTIME_ENV, None)
        try:
            return zenoh.open(conf)
        except BaseException as exc:  # pyo3's PanicException (not an Exception): zenoh could not read it
            if type(exc).__name__ != "PanicException":
                raise
            raise ConfigError(f"{RUNTIME_ENV}={os.environ.get(RUNTIME_ENV)!r}: zenoh cannot start its runtimes "
                              f"with it ({str(exc).splitlines()[0][:160]}); fix it or unset it") from None
        finally:
            if own is None:
                os.environ.pop(RUNTIME_ENV, None)
            else:
                os.environ[RUNTIME_ENV] = own


class Publisher:
    """A zenoh publisher that puts every payload with rmw_zenoh's attachment: a sequence number
    counted from 1, the source timestamp (wall clock, ns since the Unix epoch) and its GID; and on
    each of the topic's sub-streams (common/protocol/topics.py) the payloads it carries, read from
    the stamp, and every payload sent again (stamped no later than the newest put)."""

    __slots__ = ("_newest", "_pub", "_subs", "gid", "sequence")

    def __init__(self, pub, gid: bytes, subs: list = ()):
        self._pub, self.gid, self.sequence = pub, gid, 0
        self._subs = list(subs)  # (zenoh publisher, Substream)
        self._newest = -1

    def put(self, payload: bytes) -> None:
        self.sequence += 1
        att = attachment(self.sequence, time.time_ns(), self.gid)
        self._pub.put(payload, attachment=att)
        if self._subs:
            ns = peek_stamp_ns(payload)
            if ns is None:
                return  # no stamp, no tick: garbage, which the topic itself still carries
            tick = ns_to_tick(ns)
            again, self._newest = tick <= self._newest, max(tick, self._newest)
            for pub, sub in self._subs:
                if again or sub.carries(tick):
                    pub.put(payload, attachment=att)

    @property
    def matched(self) -> bool:
        """Some subscriber takes the topic or one of its sub-streams."""
        return any(p.matching_status.matching for p in (self._pub, *(pub for pub, _ in self._subs)))

    @property
    def key_expr(self) -> str:
        return str(self._pub.key_expr)


class Bus:
    """A zenoh session keyed by robot namespace. Publishers block rather than drop (lockstep needs all).

    `node`: the ROS 2 node name this bus appears as (its liveliness tokens); None declares none
    (tools, tests). `domain_id`: ROS_DOMAIN_ID, the first chunk of every data key."""

    def __init__(self, session: zenoh.Session, namespace: str = DEFAULT_NAMESPACE, node: str | None = None,
                 domain_id: int = ros2.DEFAULT_DOMAIN_ID):
        self.session = session
        self.namespace = namespace
        self.node, self.domain_id = node, domain_id
        self._keep: list = []  # subscribers are undeclared when garbage-collected
        # undeclared on close: a publisher dropped after its session closed stays allocated
        self._publishers: list = []
        self._delivered: dict[str, list[int]] = {}  # topic -> [samples delivered]
        self._zid = str(session.zid())
        self._entities = 0  # entity ids within the node; the node itself is 0
        # zenav's health tokens: under the namespace (and the domain, when not the default one)
        self._alive_root = namespace if domain_id == ros2.DEFAULT_DOMAIN_ID else f"{domain_id}/{namespace}"
        if node is not None:
            self._token(ros2.node_token(domain_id, self._zid, 0, namespace, node))

    @classmethod
    def open(cls, connect: Iterable[str] = (), listen: Iterable[str] = (),
             namespace: str = DEFAULT_NAMESPACE, connect_timeout_s: float = 5.0, node: str | None = None,
             domain_id: int = ros2.DEFAULT_DOMAIN_ID, router: str | None = None, link=None,
             shared_memory: bool = False, one_runtime: bool = True) -> Bus:
        """`router`: an rmw_zenoh router's endpoint (`--ros2`), connected to besides `connect`;
        `shared_memory`: see session_config; `one_runtime`: ONE_RUNTIME, unless the user set
        ZENOH_RUNTIME (a router opens with zenoh's own runtimes)."""
        connect = list(connect) + ([router] if router else [])
        try:
            session = _zenoh_open(session_config(connect, listen, link, shared_memory), one_runtime)
        except zenoh.ZError as exc:
            raise BusError(f"cannot open zenoh session (listen {list(listen) or 'ephemeral'}): {exc}; "
                           "pick a free port or another --listen endpoint") from exc
        bus = cls(session, namespace, node, domain_id)
        if connect and not bus._wait_for_any_peer(connect_timeout_s):
            session.close()
            hint = f"is a router (zenav router) running at {router}?" if router and connect == [router] \
                else "is the supervisor (zenav run) listening there?"
            raise BusError(f"no zenoh peer answered at {', '.join(connect)} within {connect_timeout_s:g} s; "
                           + hint)
        return bus

    def _wait_for_any_peer(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if list(self.session.info.peers_zid()) or list(self.session.info.routers_zid()):
                return True
            time.sleep(0.01)
        return False

    def key(self, topic_name: str) -> str:
        """The topic's name under the namespace, `carter/odom`: what recordings call it."""
        return f"{self.namespace}/{topic_name}"

    def wire_key(self, topic_name: str) -> str:
        """The topic's data key on the wire, rmw_zenoh's: `0/carter/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_...`."""
        return ros2.topic_key(self.domain_id, self.namespace, topic_name, topic(topic_name).msgtype)

    def _token(self, key: str) -> str:
        self._keep.append(self.session.liveliness().declare_token(key))
        return key

    def _endpoint(self, kind: str, topic_name: str) -> str:
        """Declare the ROS 2 graph token of a publisher or subscription; the token's text either way."""
        self._entities += 1
        token = ros2.endpoint_token(self.domain_id, self._zid, 0, self._entities, kind, self.namespace,
                                    self.node or "_", topic_name, topic(topic_name).msgtype)
        return self._token(token) if self.node is not None else token

    def publisher(self, topic_name: str) -> Publisher:
        """The topic's publisher, and one per sub-stream of it (no graph tokens for those)."""
        topic(topic_name)  # unknown names fail here, not silently on the wire
        key = self.wire_key(topic_name)
        main = self._declare_publisher(key)
        subs = [(self._declare_publisher(f"{key}/{s.chunk}"), s) for s in substreams(topic_name)]
        return Publisher(main, ros2.gid(self._endpoint(ros2.PUBLISHER, topic_name)), subs)

    def _declare_publisher(self, key: str):
        pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                             priority=zenoh.Priority.REAL_TIME, express=True)
        self._publishers.append(pub)
        return pub

    def subscribe(self, topic_name: str, callback: Callable[[bytes], None],
                  substream: Substream | None = None, inline: bool = False) -> None:
        """Call `callback(payload_bytes)` for every sample on the topic (on `substream` of it: only
        the ticks that carries, and re-sent samples). Samples are counted by topic (`deliveries`);
        the graph token names the topic either way.

        By default the callback runs on a Python thread of its own, which zenoh hands each sample
        to. `inline`: on zenoh's network thread itself, one thread wake-up fewer per sample, for a
        callback that returns quickly and calls no zenoh operation (it holds up the process's
        network I/O while it runs): the inboxes, which decode and store."""
        topic(topic_name)
        key = self.wire_key(topic_name) + ("" if substream is None else f"/{substream.chunk}")
        count = self._delivered.setdefault(topic_name, [0])

        def on_sample(sample) -> None:
            count[0] += 1
            callback(sample.payload.to_bytes())

        handler = zenoh.handlers.Callback(on_sample, indirect=False) if inline else on_sample
        self._keep.append(self.session.declare_subscriber(key, handler))
        self._endpoint(ros2.SUBSCRIPTION, topic_name)

    def deliveries(self) -> dict[str, int]:
        """Samples delivered to this bus's subscriptions so far, by topic."""
        return {name: c[0] for name, c in self._delivered.items()}

    def declare_alive(self, process: str, prefix: str = HEALTH_PREFIX):
        """Liveliness token `<ns>/<prefix>/<process>`: it vanishes when the process dies or closes."""
        token = self.session.liveliness().declare_token(f"{self._alive_root}/{prefix}/{process}")
        self._keep.append(token)
        return token

    def watch_alive(self, callback: Callable[[str, bool], None], prefix: str = HEALTH_PREFIX) -> None:
        """`callback(process, alive)` for every token appearing (True) or vanishing (False)."""
        prefix = f"{self._alive_root}/{prefix}/"

        def on_sample(sample):
            name = str(sample.key_expr)[len(prefix):]
            callback(name, sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(prefix + "*", on_sample, history=True)
        self._keep.append(sub)

    def watch_graph(self, callback: Callable[[dict, bool], None]) -> None:
        """`callback(fields, alive)` for every ROS 2 graph token of this domain appearing or vanishing
        (fields as common/protocol/ros2.parse_token gives them; tokens that are not one are skipped)."""

        def on_sample(sample):
            fields = ros2.parse_token(str(sample.key_expr))
            if fields is not None:
                callback(fields, sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(f"{ros2.ADMIN_SPACE}/{self.domain_id}/**",
                                                           on_sample, history=True)
        self._keep.append(sub)

    def close(self) -> None:
        publishers, self._publishers = self._publishers, []
        for pub in publishers:
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass  # already gone with its session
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
        if all(p.matched if isinstance(p, Publisher) else p.matching_status.matching for p in publishers):
            return True
        time.sleep(0.001)
    return False
