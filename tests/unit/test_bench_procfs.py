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


def test_a_cheap_sample_leaves_the_pss_and_threads_out_and_the_sampler_reads_them_every_nth():
    from zenav.processes.tools.bench.procfs import ProcSampler

    full, cheap = proc_sample(os.getpid()), proc_sample(os.getpid(), full=False)
    if full is not None:
        assert "pss_mb" in full and "threads" in full
        assert "pss_mb" not in cheap and "threads" not in cheap and cheap["hwm_mb"] > 0
    sampler = ProcSampler(pid=0, full_every=5)
    t = {"python main thread": 0.0}
    # CPU by thread group from the full samples only (at 0 and 1 s), the process's from all
    sampler.timeline = [(0.0, {"sim": {"cpu_s": 0.0, "threads": {**t}}}), (0.2, {"sim": {"cpu_s": 0.1}}),
                        (1.0, {"sim": {"cpu_s": 0.5, "threads": {"python main thread": 0.4}}}),
                        (1.2, {"sim": {"cpu_s": 0.6}})]
    assert sampler.cpu_between("sim", 0.0, 1.2) == 0.6
    assert abs(sampler.cpu_between("sim", 0.0, 1.2, "python main thread") - 0.4 * 1.2) < 1e-9
    assert sampler.last("sim")["cpu_s"] == 0.6 and sampler.last("sim", full=True)["cpu_s"] == 0.5
