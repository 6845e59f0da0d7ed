"""Told to stop, a lockstep process still handles the ticks the run had reached whose inputs are in
(the mapper's last scan), then stops at the first that stays incomplete, and never waits for ticks
the run goes on to after the stop."""

from __future__ import annotations

import logging
from types import SimpleNamespace

from zenav.common.protocol.topics import inputs_of
from zenav.common.recording.sinks import HeldRerun, NullRerun
from zenav.common.runtime import loop
from zenav.common.runtime.inbox import Inbox
from zenav.common.runtime.logs import RateLimitedLog
from tests.samples import feed


class Shell:
    def __init__(self):
        self.handled = []

    def on_tick(self, tick, inputs):
        self.handled.append((tick, sorted(inputs)))
        return []


class Outbox:
    def new_tick(self): ...
    def record(self): ...


def mapper_at(tick: int):
    log = logging.getLogger("test")
    box = Inbox("mapper", inputs_of("mapper", "ekf"), False, RateLimitedLog(log), clock_waited=False)
    box.start_at(tick)
    ctx = SimpleNamespace(rerun=HeldRerun(NullRerun()), drops=RateLimitedLog(log), log=log, stats={})
    return box, ctx, Shell()


def test_the_ticks_reached_are_handled_and_the_first_incomplete_one_ends_it(monkeypatch):
    monkeypatch.setattr(loop, "DRAIN_WAIT_S", 0.05)
    box, ctx, shell = mapper_at(0)
    for k in (0, 6):
        feed(box, "scan", k)
        feed(box, "estimate/ekf", k)
    feed(box, "scan", 12)  # the run reached 12, but its estimate never came
    loop._drain("mapper", ctx, shell, box, Outbox(), 0)
    assert [k for k, _ in shell.handled] == [0, 6]
    assert shell.handled[0][1] == ["estimate/ekf", "scan"]
    assert ctx.stats["drained_ticks"] == 2


def test_ticks_beyond_the_newest_stamp_at_the_stop_are_not_waited_for(monkeypatch):
    box, ctx, shell = mapper_at(0)
    feed(box, "scan", 0)
    feed(box, "estimate/ekf", 0)
    asked = []
    take = box.take
    monkeypatch.setattr(box, "take", lambda tick, timeout_s: asked.append(tick) or take(tick, timeout_s))
    loop._drain("mapper", ctx, shell, box, Outbox(), 0)
    # the run had reached 0: tick 6 is never asked for, so a process stopped alone mid-run (the sim
    # going on) leaves at once
    assert asked == [0] and [k for k, _ in shell.handled] == [0] and ctx.stats["drained_ticks"] == 1
