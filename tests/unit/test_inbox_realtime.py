"""The realtime inbox without a bus: the mapper's estimate taken at its scan's stamp (waited for a
little, then the nearest within a tick, counted; with none the scan is dropped), each scan handed
over once at its own stamp, and a due tick kept when the clock moves on before its inputs are in."""

from __future__ import annotations

import logging
import threading
import time

import pytest

from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import encode
from zenav.common.errors import ConfigError
from zenav.common.protocol.topics import TOPICS, Input, inputs_of
from zenav.common.runtime import inbox as inbox_module
from zenav.common.runtime.inbox import MATCH_HISTORY_TICKS, MATCH_WAIT_S, Inbox
from zenav.common.runtime.logs import RateLimitedLog
from tests.samples import sample


def mapper_inbox() -> Inbox:
    return Inbox("mapper", inputs_of("mapper"), True, RateLimitedLog(logging.getLogger("test")))


def put(box: Inbox, name: str, tick: int) -> None:
    msg = messages.clock(tick_to_ns(tick)) if name == "clock" else sample(name, tick_to_ns(tick))
    box.callback(name)(encode(msg, TOPICS[name].msgtype))


def scan_with_estimates(estimates, scan: int) -> Inbox:
    """A mapper's inbox holding `estimates` (ticks), then the scan and the clock of tick `scan`."""
    box = mapper_inbox()
    for k in estimates:
        put(box, "estimate/ekf", k)
    put(box, "scan", scan)
    put(box, "clock", scan)
    return box


def estimate_tick(inputs: dict) -> int:
    return messages.stamp_ns(inputs["estimate/ekf"]) // tick_to_ns(1)


def test_the_mapper_is_handed_the_estimate_of_its_scans_tick_not_the_newest():
    box = scan_with_estimates(range(9), 6)
    tick, inputs = box.take_latest(0.5)
    assert tick == 6 and estimate_tick(inputs) == 6
    assert box.drops.counts == {}


def test_the_estimate_of_the_scans_tick_is_waited_for_when_it_has_not_come_yet(monkeypatch):
    monkeypatch.setattr(inbox_module, "MATCH_WAIT_S", 2.0)  # the late estimate comes well inside it
    box = mapper_inbox()
    put(box, "estimate/ekf", 5)
    put(box, "scan", 6)
    put(box, "clock", 6)
    late = threading.Timer(0.05, put, (box, "estimate/ekf", 6))
    late.start()
    got = box.take_latest(3.0)
    late.join()
    assert got is not None and estimate_tick(got[1]) == 6 and box.drops.counts == {}


def test_an_estimate_that_never_comes_gives_the_nearest_older_one_counted():
    box = scan_with_estimates((4, 5), 6)
    t0 = time.monotonic()
    got = box.take_latest(1.0)
    assert got is not None and estimate_tick(got[1]) == 5
    assert time.monotonic() - t0 >= MATCH_WAIT_S * 0.9
    assert box.drops.counts == {"estimate/ekf": 1}


def test_a_lost_estimate_gives_the_nearest_held_without_waiting():
    box = scan_with_estimates((4, 5, 7, 8), 6)
    got = box.take_latest(MATCH_WAIT_S / 5)  # no wait: a newer estimate says tick 6's is gone
    assert got is not None and estimate_tick(got[1]) == 7 and box.drops.counts == {"estimate/ekf": 1}


def test_a_scan_is_handed_over_once():
    box = scan_with_estimates(range(13), 6)
    assert box.take_latest(0.5)[0] == 6
    put(box, "clock", 12)  # the scan of tick 12 is still on its way
    assert box.take_latest(0.05) is None
    put(box, "scan", 12)
    tick, inputs = box.take_latest(0.5)
    assert tick == 12 and estimate_tick(inputs) == 12


def test_an_estimate_more_than_a_tick_off_the_scan_drops_the_scan(monkeypatch):
    monkeypatch.setattr(inbox_module, "MATCH_WAIT_S", 0.01)
    box = scan_with_estimates(range(3), 6)  # the estimator stopped at tick 2
    assert box.take_latest(0.3) is None
    assert box.drops.counts == {"scan": 1}
    put(box, "estimate/ekf", 12)
    put(box, "scan", 12)
    tick, inputs = box.take_latest(0.5)
    assert tick == 12 and estimate_tick(inputs) == 12 and box.drops.counts == {"scan": 1}


def test_the_mapper_handles_a_scan_at_its_stamp_when_the_clock_has_moved_on():
    box = mapper_inbox()
    put(box, "clock", 6)
    put(box, "clock", 12)  # the mapper was busy: scan 6 is still to be handled, at tick 6
    for k in range(6, 13):
        put(box, "estimate/ekf", k)
    put(box, "scan", 6)
    tick, inputs = box.take_latest(0.5)
    assert tick == 6 and estimate_tick(inputs) == 6


def test_a_due_tick_is_kept_when_the_clock_moves_on_before_it_is_taken():
    box = Inbox("planner", inputs_of("planner"), True, RateLimitedLog(logging.getLogger("test")))
    box.callback("goal_pose")(encode(sample("goal_pose", 0), TOPICS["goal_pose"].msgtype))
    put(box, "estimate/ekf", 3)
    put(box, "clock", 3)
    put(box, "clock", 4)  # the planner runs at 3 (6k + 3), not at 4: 3 is still due
    tick, _ = box.take_latest(0.5)
    assert tick == 3
    assert box.take_latest(0.05) is None  # and once


def test_an_input_taken_at_a_lagged_inputs_stamp_is_refused():
    inputs = [Input("clock"), Input("scan", lag=3), Input("estimate/ekf", at_stamp_of="scan")]
    with pytest.raises(ConfigError, match="unlagged"):
        Inbox("mapper", inputs, True, RateLimitedLog(logging.getLogger("test")))


@pytest.mark.parametrize("every", [1, 6])  # an estimate a tick, a cloud a scan
def test_old_messages_are_let_go_by_their_age(every):
    box = mapper_inbox()
    for k in range(0, 1000, every):
        put(box, "estimate/ekf", k)
    kept, last = sorted(box._history["estimate/ekf"]), max(range(0, 1000, every))
    assert kept[-1] == last and kept[0] >= last - MATCH_HISTORY_TICKS


def test_a_process_without_matched_inputs_takes_the_newest():
    box = Inbox("controller", inputs_of("controller"), True, RateLimitedLog(logging.getLogger("test")))
    box.callback("goal_pose")(encode(sample("goal_pose", 0), TOPICS["goal_pose"].msgtype))
    for k in range(9):
        put(box, "estimate/ekf", k)
    put(box, "scan", 6)
    put(box, "map_odom", 6)
    put(box, "clock", 7)
    tick, inputs = box.take_latest(0.5)
    assert tick == 7 and estimate_tick(inputs) == 8
