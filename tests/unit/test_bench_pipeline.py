"""The bench's observer of a run's bus."""

from __future__ import annotations

from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import encode
from zenav.common.protocol.topics import TOPICS
from zenav.processes.tools.bench.pipeline import TickObserver


class FakeBus:
    def __init__(self):
        self.callbacks = {}

    def subscribe(self, name, callback, inline=False):
        self.callbacks[name] = callback


def test_tick_observer_measures_clock_to_cmd_vel_per_tick():
    bus = FakeBus()
    obs = TickObserver(bus)
    for k in range(5):
        bus.callbacks["clock"](encode(messages.clock(tick_to_ns(k)), TOPICS["clock"].msgtype))
        bus.callbacks["cmd_vel"](encode(messages.twist_stamped(tick_to_ns(k), 0.1, 0.0), TOPICS["cmd_vel"].msgtype))
    bus.callbacks["clock"](b"garbage")  # dropped, not raised
    fig = obs.figures(realtime=True)
    assert fig["ticks"] == 5 and fig["missing_ticks"] == 0
    assert fig["tick_latency_ms"]["n"] == 5 and fig["tick_latency_ms"]["min"] >= 0
    assert fig["steady_rtf"] > 0
    assert fig["late_ticks"] >= 0 and fig["behind_schedule_ms"]["n"] == 5
