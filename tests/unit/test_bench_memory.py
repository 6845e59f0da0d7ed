"""The bench's memory of all processes together: summed peak RSS (per process, at its own peak)
and the peak over time of the summed PSS (at one moment), from the sampler's timeline; and a real
process's PSS read from /proc."""

from __future__ import annotations

import os
from pathlib import Path

from zenav.processes.tools.bench.procfs import ProcSampler, pss_mb


def snap(**mb):
    return {name: {"hwm_mb": hwm, "pss_mb": pss} for name, (hwm, pss) in mb.items()}


def test_memory_together_sums_each_peak_rss_and_takes_the_peak_of_the_summed_pss():
    sampler = ProcSampler(pid=0)
    sampler.timeline = [(0.0, snap(sim=(100, 40), mapper=(120, 50))),
                        (0.2, snap(sim=(150, 90), mapper=(120, 20))),  # sim peaks, mapper shrinks
                        (0.4, snap(sim=(150, 60), mapper=(200, 70)))]  # mapper peaks later
    got = sampler.memory_together()
    assert got == {"summed_peak_rss_mb": 350.0, "peak_summed_pss_mb": 130.0}


def test_pss_of_this_process_is_positive_and_at_most_its_rss():
    status = Path(f"/proc/{os.getpid()}/status").read_text()
    rss = next(int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS")) / 1024
    assert 0 < pss_mb(os.getpid()) <= rss + 1
    assert pss_mb(2 ** 22 + 1) == 0.0  # no such process (above any pid_max)
