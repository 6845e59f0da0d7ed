"""A Rerun sink that is closed leaves nothing behind in its process: not its recording stream, not
its layout's blueprint stream, not their threads or what was logged to them."""

from __future__ import annotations

import gc

import numpy as np

from tests.samples import native_threads, rss_mib
from zenav.common.recording.blueprint import layout
from zenav.common.recording.recovery import rrd_is_complete
from zenav.common.recording.sinks import RerunSink

SINKS = 16
POINTS = 1000  # per log: 12 kB, 200 logs a sink, so that a sink kept alive keeps ~2.4 MB




def test_sinks_opened_and_closed_in_turn_leave_no_thread_and_no_memory_behind(tmp_path):
    rng = np.random.default_rng(0)
    threads, rss = [], []
    for i in range(SINKS):
        sink = RerunSink(tmp_path / f"{i}.rrd", f"rid{i}", layout((10.0, 10.0)))
        for tick in range(200):
            sink.set_tick(tick)
            sink.points("world/points", rng.random((POINTS, 3)))
        sink.close()
        sink.points("world/points", rng.random((POINTS, 3)))  # after close: goes nowhere, no error
        del sink
        gc.collect()
        threads.append(native_threads())
        rss.append(rss_mib())
    assert rrd_is_complete(tmp_path / f"{SINKS - 1}.rrd")
    # each sink kept alive would add its threads (four with its layout) and its data every time
    assert threads[-1] - threads[1] < SINKS - 2, threads
    assert rss[-1] - rss[1] < 1.0 * (SINKS - 2), rss
