"""The tick inbox without a bus: the stamp read from the bytes, inputs a process never handles
skipped undecoded, repeated payloads re-stamped instead of decoded, bad input still counted."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import decode, encode, peek_stamp_ns
from zenav.common.runtime.inbox import FUTURE_WINDOW_TICKS, Inbox
from zenav.common.runtime.logs import RateLimitedLog
from zenav.common.protocol.topics import PLAN_LAG, PROCESSES, TOPICS, inputs_of
from tests.samples import sample


def inbox(process: str, realtime: bool = False) -> Inbox:
    return Inbox(process, inputs_of(process), realtime, RateLimitedLog(logging.getLogger("test")))


def cmd_vel(tick: int, v: float) -> bytes:
    return encode(messages.twist_stamped(tick_to_ns(tick), v, 0.0), TOPICS["cmd_vel"].msgtype)


# every topic some process waits for: all are header-first types, or Clock
INPUT_TOPICS = sorted({i.topic for p in PROCESSES for i in inputs_of(p, points=True)})


@pytest.mark.parametrize("name", INPUT_TOPICS)
def test_the_stamp_read_from_the_bytes_is_the_decoded_one(name):
    ns = tick_to_ns(123457) + 1
    raw = encode(sample(name, ns), TOPICS[name].msgtype)
    assert peek_stamp_ns(raw) == messages.stamp_ns(decode(raw, TOPICS[name].msgtype)) == ns
    assert peek_stamp_ns(raw[:11]) is None


def test_the_mapper_skips_estimates_of_ticks_it_does_not_handle_and_keeps_its_own():
    box = inbox("mapper")
    cb = box.callback("estimate/ekf")
    box.callback("clock")(encode(messages.clock(0), TOPICS["clock"].msgtype))
    for k in range(13):
        cb(encode(sample("estimate/ekf", tick_to_ns(k)), "nav_msgs/msg/Odometry"))
    held = sorted(k for (name, k) in box._held if name == "estimate/ekf")
    assert held == [0, 6, 12]


def test_garbage_is_still_counted_and_far_future_stamps_are_decoded_to_be_dropped():
    box = inbox("mapper")
    box.callback("clock")(encode(messages.clock(0), TOPICS["clock"].msgtype))
    cb = box.callback("estimate/ekf")
    cb(b"garbage")
    raw = bytearray(encode(sample("estimate/ekf", tick_to_ns(10**6)), "nav_msgs/msg/Odometry"))
    cb(bytes(raw))  # not a tick the mapper handles, but far beyond any tick it will: bogus
    nan = sample("estimate/ekf", tick_to_ns(6))
    nan.pose.pose.position.x = float("nan")
    cb(encode(nan, "nav_msgs/msg/Odometry"))
    assert box.drops.counts["estimate/ekf"] == 3
    assert not box._held.get(("estimate/ekf", 6))


def test_a_plan_sent_again_is_restamped_not_decoded_and_a_changed_one_is_decoded():
    box = inbox("controller")
    cb = box.callback("plan")
    poses = messages.path_poses(tick_to_ns(3), np.ones((30, 4)))
    first = encode(messages.path_message(tick_to_ns(3), poses), "nav_msgs/msg/Path")
    again = encode(messages.path_message(tick_to_ns(9), poses), "nav_msgs/msg/Path")
    cb(first)
    cb(again)
    late = PLAN_LAG  # the controller takes the plan PLAN_LAG ticks late
    a, b = box._held[("plan", 3 + late)], box._held[("plan", 9 + late)]
    assert b.poses is a.poses and messages.stamp_ns(b) == tick_to_ns(9)
    assert encode(b, "nav_msgs/msg/Path") == again
    moved = np.ones((30, 4))
    moved[7, 0] = 2.0
    cb(encode(messages.path_with_z(tick_to_ns(15), moved), "nav_msgs/msg/Path"))
    c = box._held[("plan", 15 + late)]
    assert c.poses is not a.poses and c.poses[7].pose.position.x == 2.0
    # a NaN in a pose of a repeat that is not a repeat is still caught
    bad = messages.path_with_z(tick_to_ns(21), moved)
    bad.poses[3].pose.position.y = float("inf")
    cb(encode(bad, "nav_msgs/msg/Path"))
    assert box.drops.counts["plan"] == 1 and ("plan", 21 + late) not in box._held


def test_the_sim_joins_at_tick_0_without_a_clock_and_takes_the_cmd_vel_stamped_k():
    box = inbox("sim")
    box.start_at(0)
    assert box.wait_first_tick(0.0) == 0
    cb = box.callback("cmd_vel")
    cb(cmd_vel(0, 0.5))
    cb(cmd_vel(0, 9.0))  # a second copy of tick 0: the first one wins
    cb(cmd_vel(1, 0.7))
    assert messages.twist_vw(box.take(0, 1.0)["cmd_vel"]) == (0.5, 0.0)
    cb(cmd_vel(0, 3.0))  # stale: tick 0 is handled
    assert messages.twist_vw(box.take(1, 1.0)["cmd_vel"]) == (0.7, 0.0)
    assert box.take(2, 0.05) is None  # neither the stale command nor a later one stands in
    assert box.drops.counts == {}


def test_the_sim_drops_and_counts_a_cmd_vel_stamped_beyond_the_future_window():
    box = inbox("sim")
    box.start_at(0)
    cb = box.callback("cmd_vel")
    cb(cmd_vel(FUTURE_WINDOW_TICKS, 0.5))  # as far ahead as is believed
    cb(cmd_vel(FUTURE_WINDOW_TICKS + 1, 0.5))
    assert box.drops.counts == {"cmd_vel": 1}
    assert ("cmd_vel", FUTURE_WINDOW_TICKS) in box._held
    assert ("cmd_vel", FUTURE_WINDOW_TICKS + 1) not in box._held


def test_realtime_newest_is_the_newest_stamp_not_the_last_to_come():
    box = inbox("sim", realtime=True)
    box.start_at(0)
    assert box.newest("cmd_vel") is None
    cb = box.callback("cmd_vel")
    cb(cmd_vel(5, 0.5))
    cb(cmd_vel(3, 0.3))  # overtaken on the way
    tick, msg = box.newest("cmd_vel")
    assert tick == 5 and messages.twist_vw(msg) == (0.5, 0.0)


def test_realtime_a_stamp_far_ahead_of_the_owners_tick_is_dropped_and_counted():
    box = inbox("sim", realtime=True)
    box.start_at(0)
    box.at_tick(10)
    cb = box.callback("cmd_vel")
    cb(cmd_vel(10 + FUTURE_WINDOW_TICKS + 1, 9.0))
    assert box.drops.counts == {"cmd_vel": 1} and box.newest("cmd_vel") is None
    cb(cmd_vel(10 + FUTURE_WINDOW_TICKS, 0.5))
    assert box.newest("cmd_vel")[0] == 10 + FUTURE_WINDOW_TICKS and box.drops.counts == {"cmd_vel": 1}


def test_realtime_a_stamp_far_ahead_of_the_newest_clock_is_dropped_and_counted():
    box = inbox("controller", realtime=True)
    box.callback("clock")(encode(messages.clock(tick_to_ns(20)), TOPICS["clock"].msgtype))
    cb = box.callback("estimate/ekf")
    cb(encode(sample("estimate/ekf", tick_to_ns(20 + FUTURE_WINDOW_TICKS + 1)), "nav_msgs/msg/Odometry"))
    assert box.drops.counts == {"estimate/ekf": 1} and box.newest("estimate/ekf") is None
    cb(encode(sample("estimate/ekf", tick_to_ns(21)), "nav_msgs/msg/Odometry"))
    assert box.newest("estimate/ekf")[0] == 21
