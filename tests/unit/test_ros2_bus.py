"""The bus on the wire as a ROS 2 peer sees it: rmw_zenoh's keys, attachments and graph tokens for
every process and every topic it publishes or subscribes to (real zenoh sessions on loopback)."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from zenav.common.protocol import ros2
from zenav.common.protocol.codec import read_attachment
from zenav.common.protocol.topics import PROCESSES, SUPERVISOR, TOPICS, inputs_of, published_by
from zenav.common.runtime.bus import Bus, session_config, wait_until_matched
from zenav.common.runtime.spawn import free_port
from zenav.common.runtime.stand_in import awaited_topics, external_processes
from zenav.common.errors import ZenavError

# what each process declares: its outputs and events; its scheduled inputs (the supervisor's own)
OUTPUTS = {p: [t.name for t in published_by(p)] + (["events"] if p != "sim" else []) for p in PROCESSES}
OUTPUTS[SUPERVISOR] = ["goal_pose", "events"]
INPUTS = {p: sorted({i.topic for i in inputs_of(p)}) for p in PROCESSES}
INPUTS[SUPERVISOR] = ["events", "ground_truth/odom"]


@pytest.fixture(scope="module")
def observer():
    port = free_port()
    s = zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"]))
    yield s, f"tcp/127.0.0.1:{port}"
    s.close()


def _graph(session) -> list[dict]:
    return [ros2.parse_token(str(r.ok.key_expr)) for r in session.liveliness().get("@ros2_lv/0/**", timeout=1.0)
            if r.ok is not None]


def _wait_graph(session, n: int) -> list[dict]:
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        graph = [g for g in _graph(session) if g is not None]
        if len(graph) >= n:
            return graph
        time.sleep(0.05)
    return graph


@pytest.mark.parametrize("process", [*PROCESSES, SUPERVISOR])
def test_graph_tokens_keys_and_attachments(observer, process):
    session, endpoint = observer
    samples: list = []
    got = threading.Event()

    def on_sample(s):
        samples.append((str(s.key_expr), s.attachment.to_bytes() if s.attachment else None))
        got.set()

    sub = session.declare_subscriber("0/carter/**", on_sample)
    with Bus.open(connect=[endpoint], namespace="carter", node=process) as bus:
        pubs = {n: bus.publisher(n) for n in OUTPUTS[process]}
        for n in INPUTS[process]:
            bus.subscribe(n, lambda raw: None)
        graph = _wait_graph(session, 1 + len(pubs) + len(INPUTS[process]))
        assert wait_until_matched(list(pubs.values()), 5.0)
        t0 = time.time_ns()
        for _ in range(2):
            for pub in pubs.values():
                pub.put(b"\x00\x01\x00\x00payload")
        deadline = time.monotonic() + 5
        while len(samples) < 2 * len(pubs) and time.monotonic() < deadline:
            time.sleep(0.01)
    sub.undeclare()
    zid = str(bus.session.zid())
    nodes = [g for g in graph if g["kind"] == ros2.NODE]
    assert [(g["zid"], g["node"], g["namespace"], g["enclave"]) for g in nodes] == [(zid, process, "/carter", "/")]
    for kind, names in ((ros2.PUBLISHER, OUTPUTS[process]), (ros2.SUBSCRIPTION, INPUTS[process])):
        mine = {g["topic"]: g for g in graph if g["kind"] == kind and g["zid"] == zid}
        assert set(mine) == {f"/carter/{n}" for n in names}
        for n in names:
            g = mine[f"/carter/{n}"]
            assert (g["node"], g["type"], g["type_hash"], g["qos"]) == (
                process, ros2.dds_type_name(TOPICS[n].msgtype), ros2.type_hash(TOPICS[n].msgtype), ros2.ZENAV_QOS)
    by_key: dict[str, list] = {}
    for key, att in samples:
        by_key.setdefault(key, []).append(read_attachment(att))
    assert set(by_key) == {bus.wire_key(n) for n in pubs}
    gids = set()
    for key, atts in by_key.items():
        assert [a[0] for a in atts] == [1, 2]  # a sequence per publisher, from 1
        assert all(abs(a[1] - t0) < 5e9 for a in atts)  # source time: ns since the Unix epoch
        assert atts[0][2] == atts[1][2]
        gids.add(atts[0][2])
    assert len(gids) == len(pubs)


def test_subscriber_hears_a_ros2_publisher(observer):
    session, endpoint = observer
    heard: list[bytes] = []
    with Bus.open(connect=[endpoint], namespace="carter", node="sim") as bus:
        bus.subscribe("cmd_vel", heard.append)
        pub = session.declare_publisher(ros2.topic_key(0, "carter", "cmd_vel", "geometry_msgs/msg/TwistStamped"))
        deadline = time.monotonic() + 5
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        pub.put(b"twist", attachment=bytes(33))
        deadline = time.monotonic() + 5
        while not heard and time.monotonic() < deadline:
            time.sleep(0.01)
        pub.undeclare()
    assert heard == [b"twist"]


def test_bus_without_node_declares_no_graph_tokens(observer):
    session, endpoint = observer
    with Bus.open(connect=[endpoint], namespace="quiet") as bus:
        bus.publisher("odom")
        bus.subscribe("scan", lambda raw: None)
        time.sleep(0.2)
        assert [g for g in _graph(session) if g and g["namespace"] == "/quiet"] == []


def test_external_processes_and_what_the_run_awaits():
    assert external_processes("controller") == ["controller"]
    assert awaited_topics(["controller"], "ekf+map", False) == {"cmd_vel"}
    assert awaited_topics(["planner", "controller"], "ekf+map", False) == {"cmd_vel"}
    assert awaited_topics(["planner"], "ekf+map", False) == {"plan"}
    assert awaited_topics(["mapper"], "ekf", False) == {"costmap"}
    with pytest.raises(ZenavError):
        external_processes("sim")
