"""A run started from a thread that blocks SIGINT (a Ray worker's task thread does) still stops:
the block is inherited across fork and exec, and it kept the SIGINT that a SIGKILLed supervisor's
children get (spawn.die_with_parent) pending for ever, so a sweep run's five processes outlived it.
Real processes: a parent that blocks SIGINT, its child, the signal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
STOPPER = ("from zenav.common.runtime.signals import stop_on_signals\n"
           "stop = stop_on_signals()\n"
           "print('ready', flush=True)\n"
           "stop.wait()\n"
           "print('stopped', flush=True)\n")
# a parent whose main thread blocks SIGINT, as a Ray task thread does, then starts the stopper
PARENT = ("import signal, subprocess, sys, time\n"
          "from zenav.common.runtime.spawn import start\n"
          "signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})\n"
          "mode, log = sys.argv[1], open(sys.argv[2], 'w')\n"
          "cmd = [sys.executable, '-c', sys.argv[3]]\n"
          "child = start(cmd, log) if mode == 'spawn' else subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)\n"
          "print(child.pid, flush=True)\n"
          "time.sleep(600)\n")


def gone_within(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        with open(f"/proc/{pid}/stat") as f:  # a zombie (its parent not reaping it yet) is gone too
            if f.read().split(") ")[-1].startswith("Z"):
                return True
        time.sleep(0.1)
    return False


def parent_and_child(mode: str, log: Path) -> tuple[subprocess.Popen, int]:
    parent = subprocess.Popen([sys.executable, "-c", PARENT, mode, str(log), STOPPER], cwd=REPO,
                              stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    parent.stdout.close()
    deadline = time.monotonic() + 60
    while "ready" not in log.read_text():
        assert time.monotonic() < deadline and parent.poll() is None, "the child never came up"
        time.sleep(0.1)
    return parent, child


def test_a_child_started_from_a_blocking_thread_stops_when_its_parent_is_sigkilled(tmp_path):
    log = tmp_path / "child.log"
    parent, child = parent_and_child("spawn", log)
    try:
        parent.kill()  # SIGKILL: the child gets SIGINT from the kernel (PR_SET_PDEATHSIG)
        parent.wait()
        assert gone_within(child, 20), f"the child outlived its parent: {log.read_text()}"
        assert "stopped" in log.read_text()  # by its own stop, not killed
    finally:
        if not gone_within(child, 0):
            os.kill(child, signal.SIGKILL)


def test_a_process_that_inherited_a_blocked_sigint_still_stops_on_it(tmp_path):
    log = tmp_path / "child.log"
    parent, child = parent_and_child("popen", log)  # plain Popen: the block comes down to the child
    try:
        os.kill(child, signal.SIGINT)
        assert gone_within(child, 20), f"SIGINT left pending: {log.read_text()}"
        assert "stopped" in log.read_text()
    finally:
        parent.kill()
        parent.wait()
        if not gone_within(child, 0):
            os.kill(child, signal.SIGKILL)
