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
