"""A tick whose cmd_vel never came: after the sim's watchdog braked tick k-1 (its controller was
gone), the estimator holds tick k's odometry and IMU but waits for cmd_vel of k-1, which a
restarted controller never sends; once the rest of the tick has been held SKIPPED_AFTER_S it goes
on without it. Only for inputs the sim itself waits for: a late costmap is waited for as before."""

from __future__ import annotations

import logging
import time

from zenav.common.protocol.topics import inputs_of
from zenav.common.runtime import inbox as inbox_module
from zenav.common.runtime.inbox import Inbox
from zenav.common.runtime.logs import RateLimitedLog
from tests.samples import feed


def joined(process: str, tick: int) -> Inbox:
    box = Inbox(process, inputs_of(process), False, RateLimitedLog(logging.getLogger("test")), clock_waited=False)
    box.start_at(tick)
    return box


def test_the_estimator_goes_on_without_a_cmd_vel_the_sim_braked_without(monkeypatch):
    monkeypatch.setattr(inbox_module, "SKIPPED_AFTER_S", 0.3)
    box = joined("estimator", 10)
    feed(box, "odom", 11)
    feed(box, "imu", 11)  # tick 11's sim outputs: the sim is past 10, with or without cmd_vel of 10
    assert box.take(11, 0.05) is None  # first it waits, as the command may be a moment behind
    t0 = time.monotonic()
    got = None
    while got is None and time.monotonic() - t0 < 2.0:
        got = box.take(11, 0.05)
    assert got is not None and got["_missing"] == ["cmd_vel"], got
    assert time.monotonic() - t0 >= 0.25
    # the next tick comes whole again: it is waited for and taken as usual
    feed(box, "odom", 12)
    feed(box, "imu", 12)
    feed(box, "cmd_vel", 11)
    got = box.take(12, 0.05)
    assert got is not None and "_missing" not in got and set(got) == {"odom", "imu", "cmd_vel"}


def test_a_cmd_vel_that_comes_late_is_still_taken_and_an_unlagged_input_is_always_waited_for(monkeypatch):
    monkeypatch.setattr(inbox_module, "SKIPPED_AFTER_S", 0.3)
    box = joined("estimator", 10)
    feed(box, "odom", 11)
    feed(box, "imu", 11)
    assert box.take(11, 0.05) is None
    feed(box, "cmd_vel", 10)
    assert "_missing" not in box.take(11, 0.05)
    feed(box, "odom", 12)  # the IMU of 12 missing: never skipped
    feed(box, "cmd_vel", 11)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.8:
        assert box.take(12, 0.05) is None


def test_a_lagged_input_the_sim_does_not_wait_for_is_waited_for(monkeypatch):
    monkeypatch.setattr(inbox_module, "SKIPPED_AFTER_S", 0.2)
    box = joined("planner", 0)
    feed(box, "goal_pose", 0)
    feed(box, "map_odom", 0)
    feed(box, "estimate/ekf", 3)  # the costmap of 0 is late: the mapper may be slow, it will come
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.6:
        assert box.take(3, 0.05) is None
    feed(box, "costmap", 0)
    assert "_missing" not in box.take(3, 0.05)
