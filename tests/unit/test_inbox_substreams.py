"""Sub-streams: a process receives the ticks its schedule consumes and the clock only when it is
sent again; the publisher puts them on internal keys with no ROS 2 graph tokens (real zenoh
sessions on loopback), and an inbox without the clock joins and runs on its inputs' stamps."""

from __future__ import annotations

import logging
import time

import pytest

from zenav.common.protocol import ros2
from zenav.common.protocol.clock import ns_to_tick, tick_to_ns
from zenav.common.protocol.codec import encode, peek_stamp_ns
from zenav.common.protocol.topics import (PROCESSES, RESENT, TOPICS, Substream, inputs_of, marks_ticks,
                                          substreams, subscription)
from zenav.common.runtime.bus import Bus, wait_until_matched
from zenav.common.runtime.inbox import Inbox
from zenav.common.runtime.logs import RateLimitedLog
from zenav.common.runtime.spawn import free_port
from tests.samples import sample


def raw(name: str, tick: int) -> bytes:
    return encode(sample(name, tick_to_ns(tick)), TOPICS[name].msgtype)


def subscriptions(process: str, realtime: bool = False) -> dict:
    ins = inputs_of(process)
    return {i.topic: subscription(process, ins, i.topic, realtime) for i in ins}


def test_the_mapper_and_planner_take_the_estimate_at_their_own_ticks_and_nobody_the_clock():
    assert subscriptions("mapper") == {"clock": Substream(0), "scan": None, "estimate/ekf": Substream(6, 0)}
    planner = subscriptions("planner")
    assert planner["estimate/ekf"] == Substream(6, 3) and planner["costmap"] is None
    for p in ("estimator", "controller"):
        assert subscriptions(p)["clock"].chunk == RESENT
        assert all(s is None for t, s in subscriptions(p).items() if t != "clock")
    assert all(s is None for p in PROCESSES if p != "sim" for s in subscriptions(p, realtime=True).values())
    assert all(marks_ticks(p, inputs_of(p)) for p in PROCESSES if p != "sim")
    assert substreams("estimate/odom_only") == [Substream(6, 0), Substream(6, 3)]
    assert substreams("clock") == [Substream(0)] and substreams("scan") == []
    assert [k for k in range(13) if Substream(6, 3).carries(k)] == [3, 9] and not Substream(0).carries(0)



def test_a_topic_an_external_process_publishes_is_taken_whole():
    """A ROS 2 node in the estimator's place puts no sub-streams: the mapper and planner take the
    estimate itself, and the supervisor hands each child its --external."""
    from zenav.common.runtime.flags import process_parser

    for p in ("mapper", "planner"):
        ins = inputs_of(p)
        assert subscription(p, ins, "estimate/ekf", False, external=("estimator",)) is None
        assert subscription(p, ins, "estimate/ekf", False, external=("controller",)) is not None
    args = process_parser("mapper", "doc").parse_args(["--external", "estimator,controller"])
    assert args.external == "estimator,controller"

def inbox(process: str) -> Inbox:
    return Inbox(process, inputs_of(process), False, RateLimitedLog(logging.getLogger("test")), clock_waited=False)


def test_the_planner_joins_on_its_first_input_and_runs_without_the_clock():
    box = inbox("planner")
    box.callback("goal_pose")(raw("goal_pose", 0))
    box.callback("costmap")(raw("costmap", 0))  # lagged, stamped 0: the run is at tick 0
    box.callback("map_odom")(raw("map_odom", 0))
    assert box.wait_first_tick(0.0) == 0
    assert box.take(3, 0.0) is None  # the estimate of tick 3 is still missing
    box.callback("estimate/ekf")(raw("estimate/ekf", 3))
    got = box.take(3, 0.0)
    assert set(got) == {"costmap", "map_odom", "estimate/ekf", "goal_pose"}
    box.callback("clock")(raw("clock", 3))  # the clock comes only when sent again
    assert box.take_resend_request()
    assert not box._held  # the clock is not held for a tick: nothing waits for it


def test_an_inbox_without_the_clock_is_overtaken_by_newer_stamps():
    box = inbox("controller")
    box.callback("goal_pose")(raw("goal_pose", 0))
    box.callback("estimate/ekf")(raw("estimate/ekf", 0))
    assert box.wait_first_tick(0.0) == 0
    box._waiting_since = (1, time.monotonic() - 60)  # waited for tick 1 long since
    assert box.take(1, 0.0) is None  # not overtaken: nothing newer came
    box.callback("estimate/ekf")(raw("estimate/ekf", 2))
    got = box.take(1, 0.0)
    assert got["_missing"] == ["estimate/ekf"]


@pytest.fixture()
def buses():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Bus.open(listen=[endpoint], node="estimator") as a, Bus.open(connect=[endpoint], node="mapper") as b:
        yield a, b


def _wait(cond, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.01)


def test_a_substream_carries_its_ticks_and_every_resend_and_declares_no_graph_token(buses):
    pub_bus, sub_bus = buses
    heard: list[int] = []
    full: list[int] = []
    sub_bus.subscribe("estimate/ekf", lambda r: heard.append(ns_to_tick(peek_stamp_ns(r))), Substream(6, 3))
    sub_bus.subscribe("odom", lambda r: None)  # a second subscription: counted apart
    sub_bus.subscribe("estimate/odom_only", lambda r: full.append(ns_to_tick(peek_stamp_ns(r))))
    pub, other = pub_bus.publisher("estimate/ekf"), pub_bus.publisher("estimate/odom_only")
    assert wait_until_matched([pub, other], 5.0)
    for k in range(13):
        pub.put(raw("estimate/ekf", k))
        other.put(raw("estimate/odom_only", k))
    pub.put(raw("estimate/ekf", 12))  # sent again: it reaches every sub-stream
    _wait(lambda: len(heard) >= 3 and len(full) >= 13)
    time.sleep(0.2)
    assert heard == [3, 9, 12]  # its ticks, and the re-send of 12
    assert full == list(range(13))  # the topic itself: every tick
    assert sub_bus.deliveries() == {"estimate/ekf": 3, "odom": 0, "estimate/odom_only": 13}
    tokens = [ros2.parse_token(str(r.ok.key_expr)) for r in
              pub_bus.session.liveliness().get("@ros2_lv/0/**", timeout=1.0) if r.ok is not None]
    mine = [t for t in tokens if t and t["kind"] == ros2.PUBLISHER and t["node"] == "estimator"]
    assert sorted(t["topic"] for t in mine) == ["/carter/estimate/ekf", "/carter/estimate/odom_only"]
