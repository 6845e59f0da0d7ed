"""What the process-level tests share: waiting on a run's log, and finding and killing its processes."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def wait_for_line(path: Path, text: str, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        time.sleep(0.2)
    return False


def pids_of(pattern: str) -> list[int]:
    found = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()
    return [int(p) for p in found]


def sigkill_the(process: str, out: Path) -> None:
    """SIGKILL the one `process` (sim, estimator, ...) of the run writing to `out`."""
    victims = pids_of(f"zenav.processes.{process} .*{out}")
    assert len(victims) == 1, victims
    os.kill(victims[0], signal.SIGKILL)
