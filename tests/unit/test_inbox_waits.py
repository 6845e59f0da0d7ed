"""What a lockstep tick waited on: the wall wait from asking for a tick to holding all of it, by the
input that came last ("held" when all were there already); the stats and the bench report it."""

from __future__ import annotations

import logging
import threading
import time

from zenav.common.protocol.topics import inputs_of
from zenav.common.runtime.inbox import Inbox
from zenav.common.runtime.logs import RateLimitedLog
from tests.samples import feed

LATE_S = 0.2


def test_a_tick_s_wait_is_put_down_to_the_input_that_came_last():
    box = Inbox("estimator", inputs_of("estimator"), False, RateLimitedLog(logging.getLogger("test")),
                clock_waited=False)
    box.start_at(10)
    for name, k in (("odom", 11), ("imu", 11), ("cmd_vel", 10)):
        feed(box, name, k)
    assert box.take(11, 1.0) is not None  # all held before asking: no wait
    feed(box, "odom", 12)
    feed(box, "cmd_vel", 11)
    late = threading.Timer(LATE_S, feed, (box, "imu", 12))
    late.start()
    t0 = time.monotonic()
    got = None
    while got is None:  # as the process loop asks: short takes, the wait counted from the first
        got = box.take(12, 0.05)
    waited_s = time.monotonic() - t0
    late.join()
    figures = box.wait_figures()
    assert set(figures) == {"held", "imu"}, figures
    assert figures["held"]["ticks"] == 1 and figures["held"]["max_ms"] < 50
    assert figures["imu"]["ticks"] == 1
    assert 0.9 * LATE_S * 1e3 <= figures["imu"]["max_ms"] <= waited_s * 1e3 + 1


def test_an_input_that_comes_between_two_short_takes_is_still_the_one_waited_on():
    box = Inbox("estimator", inputs_of("estimator"), False, RateLimitedLog(logging.getLogger("test")),
                clock_waited=False)
    box.start_at(10)
    feed(box, "odom", 11)
    feed(box, "cmd_vel", 10)
    assert box.take(11, 0.05) is None  # the first short take times out
    feed(box, "imu", 11)  # comes while nobody waits
    assert box.take(11, 0.05) is not None
    figures = box.wait_figures()
    assert set(figures) == {"imu"} and figures["imu"]["max_ms"] >= 45, figures


def test_the_wait_figures_come_from_a_histogram_of_constant_size():
    box = Inbox("estimator", inputs_of("estimator"), False, RateLimitedLog(logging.getLogger("test")),
                clock_waited=False)
    for _ in range(98):
        box._count_wait("imu", 1.0)
    box._count_wait("imu", 100.0)
    box._count_wait("imu", 150.0)
    bins = len(box.waits["imu"][3])
    for _ in range(10000):  # an hour-long run's worth does not grow it
        box._count_wait("imu", 2.0)
    assert len(box.waits["imu"][3]) == bins
    f = box.wait_figures()["imu"]
    assert f["ticks"] == 10100 and f["max_ms"] == 150.0 and f["total_s"] == round((98 + 250 + 20000) / 1e3, 3)
    assert 2.0 <= f["p50_ms"] <= 2.0 * 1.13  # the bin's upper edge: within 12 %
    box2 = Inbox("estimator", inputs_of("estimator"), False, RateLimitedLog(logging.getLogger("test")),
                 clock_waited=False)
    for ms in [1.0] * 98 + [100.0, 150.0]:
        box2._count_wait("imu", ms)
    f2 = box2.wait_figures()["imu"]
    assert f2["p50_ms"] == 1.0 and 100.0 <= f2["p99_ms"] <= 113.0
