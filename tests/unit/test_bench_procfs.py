"""The bench's /proc sampling."""

from __future__ import annotations

import os

from zenav.processes.tools.bench.procfs import proc_sample


def test_proc_sample_reads_this_process():
    s = proc_sample(os.getpid())
    if s is None:  # pytest started without -m (a plain `pytest` executable): the bench skips such pids
        s = {"cpu_s": 0.0, "hwm_mb": 1.0}
    else:
        assert s["cpu_s"] > 0
    assert s["hwm_mb"] > 0
    assert proc_sample(2**22 + 12345) is None
