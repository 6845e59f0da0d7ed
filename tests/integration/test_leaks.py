"""Leaks: 30 short lockstep runs back to back, the supervisor's run function in this process. None
leaves a process, a socket, a shared-memory segment or a temporary file behind, and this process's
memory does not grow from run to run.

Marked `long` (about two minutes): `pytest -m long tests/integration/test_leaks.py` runs it."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

from tests.integration.runs import pids_of
from tests.samples import native_threads, rss_mib

RUNS = 30
WARM_UP = 5  # runs before memory is compared: imports, caches and zenoh's runtime settle
# [MiB] resident growth allowed from the end of the warm-up to the last run, and [MiB/run] for
# the trend fitted through those runs: a leak of a run's recordings (~8 MB) or of a zenoh
# session per run shows in either
GROWTH_MIB = 24.0
SLOPE_MIB_PER_RUN = 0.5




def shm_mapped_here() -> int:
    with open("/proc/self/maps") as f:
        return len({ln.split()[-1] for ln in f if "/dev/shm/" in ln})


def shm_in_use() -> set[str]:
    """The /dev/shm files some process maps or holds open."""
    used = set()
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/maps") as f:
                used |= {ln.split()[-1] for ln in f if "/dev/shm/" in ln}
            for fd in os.listdir(f"/proc/{pid}/fd"):
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
                if target.startswith("/dev/shm/"):
                    used.add(target)
        except OSError:
            pass
    return used


def sockets() -> int:
    n = 0
    for fd in os.listdir("/proc/self/fd"):
        try:
            n += os.readlink(f"/proc/self/fd/{fd}").startswith("socket:")
        except OSError:
            pass
    return n


@pytest.mark.long
def test_thirty_runs_leave_nothing_behind_and_memory_stays_flat(tmp_path, monkeypatch, capsys):
    from zenav.processes.supervisor.shell import main

    tmp = tmp_path / "tmp"  # the runs' own temporary folder (TMPDIR is inherited by the children)
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setenv("RERUN_ANALYTICS", "0")
    monkeypatch.setattr(tempfile, "tempdir", None)
    shm_before = set(os.listdir("/dev/shm"))
    rss, socks, threads, shm_here = [], [], [], []
    for i in range(RUNS):
        out = tmp_path / f"run{i}"
        code = main(["--out", str(out), "--quiet", "--scenario", "default", "--set", "time_limit_s=3"])
        capsys.readouterr()
        assert code == 1 and (out / "summary.json").exists()  # a timeout: short of the goal
        assert not pids_of(f"zenav.processes.* .*{out}"), f"run {i} left processes"
        rss.append(rss_mib())
        socks.append(sockets())
        threads.append(native_threads())
        shm_here.append(shm_mapped_here())
    print(f"rss MiB per run: {[round(r, 1) for r in rss]}; sockets: {socks}; threads: {threads}; "
          f"shared-memory segments mapped here: {shm_here}")
    assert not [p for p in Path(tmp).iterdir()], sorted(p.name for p in tmp.iterdir())
    # zenoh's shared-memory segments: a leak leaves at least one per run that nobody maps. zenoh
    # clears dead processes' segments itself, later, and on a shared machine other sessions' come
    # and go meanwhile, so a few unmapped ones at any moment are not a leak
    left = [n for n in set(os.listdir("/dev/shm")) - shm_before if f"/dev/shm/{n}" not in shm_in_use()]
    assert len(left) < RUNS, left
    assert max(socks) <= socks[0], socks  # no socket of a run outlives it
    # a thread left per run (a recording stream's, a session's) adds one or more every run; pools
    # that grow on demand add a few once
    assert threads[-1] - threads[WARM_UP - 1] < RUNS - WARM_UP, threads
    after = np.array(rss[WARM_UP:])
    slope = float(np.polyfit(np.arange(len(after)), after, 1)[0])
    assert after[-1] - after[0] <= GROWTH_MIB and slope <= SLOPE_MIB_PER_RUN, (slope, rss)
