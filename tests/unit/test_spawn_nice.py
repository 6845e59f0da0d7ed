"""A process started at a niceness is scheduled at it against the other processes: in a session
of its own it is alone in its autogroup, so the group's niceness is set too (os.nice alone ranks
only its own threads where the kernel groups by session)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from zenav.common.runtime.spawn import start

PROBE = ("import os; print(os.nice(0));"
         "p='/proc/self/autogroup'; print(open(p).read().split()[-1] if os.path.exists(p) else 'none')")


def test_a_child_started_at_a_niceness_has_it_and_so_has_its_autogroup(tmp_path):
    log = tmp_path / "child.log"
    with open(log, "w") as f:
        proc = start([sys.executable, "-c", PROBE], f, nice=7)
    assert proc.wait(30) == 0
    own, group = log.read_text().split()
    base = os.nice(0)
    assert int(own) == min(base + 7, 19)
    if Path("/proc/self/autogroup").exists():  # a kernel with autogroups: the session's group too
        assert group == "7"
    else:
        assert group == "none"


def test_a_child_started_without_a_niceness_keeps_its_groups_default(tmp_path):
    log = tmp_path / "child.log"
    with open(log, "w") as f:
        proc = start([sys.executable, "-c", PROBE], f)
    assert proc.wait(30) == 0
    own, group = log.read_text().split()
    assert int(own) == os.nice(0)
    assert group in ("0", "none")


def test_four_children_started_at_once_all_get_the_groups_niceness(tmp_path):
    # as the supervisor starts the processes that follow the sim's clock under --realtime
    logs = [tmp_path / f"child{i}.log" for i in range(4)]
    procs = []
    for log in logs:
        with open(log, "w") as f:
            procs.append(start([sys.executable, "-c", PROBE], f, nice=5))
    assert all(p.wait(30) == 0 for p in procs)
    groups = {log.read_text().split()[1] for log in logs}
    assert groups == ({"5"} if Path("/proc/self/autogroup").exists() else {"none"})


def test_a_write_the_kernel_refuses_for_now_is_tried_again(monkeypatch):
    # without CAP_SYS_ADMIN the kernel takes one autogroup write a tenth of a second (EAGAIN)
    from zenav.common.runtime import spawn

    written, refusals = [], [2]

    def write(fd, data):
        if refusals[0]:
            refusals[0] -= 1
            raise BlockingIOError(11, "Resource temporarily unavailable")
        written.append(data)
        return len(data)

    monkeypatch.setattr(spawn.os, "open", lambda path, flags: 99)  # no real group is touched
    monkeypatch.setattr(spawn.os, "write", write)
    monkeypatch.setattr(spawn.os, "close", lambda fd: None)
    monkeypatch.setattr(spawn.time, "sleep", lambda s: None)
    spawn.autogroup_nice(5)
    assert written == [b"5"]
