"""What the process-level tests share: waiting on a run's log, and finding and killing its processes."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest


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


REPO = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, RERUN_ANALYTICS="0")
DOWNSTREAM = ("estimator", "mapper", "planner", "controller")


_STARTED: list[subprocess.Popen] = []


def start_run(out: Path, *extra: str) -> subprocess.Popen:
    """`zenav run --out OUT --quiet EXTRA...` as a child, its stdout and stderr piped; a test that
    fails before it ends leaves it to `no_run_left_behind`."""
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "zenav.processes.supervisor", "run", "--out", str(out),
                             "--quiet", *extra], cwd=REPO, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _STARTED.append(proc)
    return proc


@pytest.fixture(autouse=True)
def no_run_left_behind():
    """After each test (imported into a test module): any run it started and left running is
    killed (its children follow by their parent-death signal) and its pipes closed."""
    yield
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:
            proc.kill()
        if proc.stdout is not None and not proc.stdout.closed:
            proc.communicate()


def wait_for_new_pid(pattern: str, old: set[int], timeout_s: float, every_s: float = 0.02) -> int | None:
    """The first pid matching `pattern` that is not in `old`, polled every every_s [s]."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        new = set(pids_of(pattern)) - old
        if new:
            return min(new)
        time.sleep(every_s)
    return None


def rerun_cli() -> str:
    import shutil
    import sys

    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert exe, "the rerun CLI ships with rerun-sdk and must be on PATH"
    return exe


def rrd_verifies(path: Path) -> bool:
    return subprocess.run([rerun_cli(), "rrd", "verify", str(path)], capture_output=True).returncode == 0


def assert_recordings_whole(out: Path, skip: tuple[str, ...] = ()) -> None:
    """Every MCAP of the run folder finished, decodable and not empty; every .rrd passes rerun's
    verify (the `*.partial*` originals and the names in `skip` aside)."""
    from zenav.common.protocol.codec import decode
    from zenav.common.recording.reader import read_mcap
    from zenav.common.recording.recovery import mcap_is_complete

    for path in sorted(out.glob("*.mcap")):
        if path.name in skip:
            continue
        assert mcap_is_complete(path), path
        n = 0
        for _, msgtype, _, raw in read_mcap(path):
            decode(raw, msgtype)
            n += 1
        assert n > 0, path
    for path in sorted(out.glob("*.rrd")):
        if path.name not in skip and not path.name.endswith(".partial.rrd"):
            assert rrd_verifies(path), path


def messages_on_disk(path: Path) -> int:
    """How many MCAP message records a (possibly unfinished) file holds up to its first bad byte."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    n = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                n += isinstance(record, Message)
        except Exception:  # noqa: BLE001 - the truncated tail ends the count
            pass
    return n


class AliveWatch:
    """When each process's liveliness token came and went, as a bystander on the bus sees it."""

    def __init__(self, bus):
        import threading

        self.lock = threading.Lock()
        self.changes: list[tuple[float, str, bool]] = []  # (monotonic time, process, alive)
        bus.watch_alive(self._on)

    def _on(self, name: str, alive: bool) -> None:
        with self.lock:
            self.changes.append((time.monotonic(), name, alive))

    def gone_at(self, name: str, after: float) -> float | None:
        with self.lock:
            return next((t for t, n, a in self.changes if n == name and not a and t >= after), None)


# A straight 9.8 m corridor with a pallet to one side (~12 s of driving): for the tests whose
# point is a fault or bad input, not the route, so their runs are a third of `default`'s.
CORRIDOR = """
name = "corridor"
description = "a straight corridor with a pallet to one side, one goal at its end"
seed = 4
time_limit_s = 60.0
start = [1.2, 2.0, 0.0]

[[goals]]
pose = [11.0, 2.0, 0.0]

[world]
size_m = [12.5, 4.0]

[[world.pallets]]
center = [7.2, 3.4]
size = [1.2, 1.0]
height_m = 1.0
"""


def corridor(folder: Path, round_trip: bool = False) -> Path:
    """CORRIDOR written as a scenario file in `folder`, for `--scenario`; `round_trip`: a second
    goal back at the start, for a run twice as long."""
    path = Path(folder) / "corridor.toml"
    back = '\n[[goals]]\npose = [1.2, 2.0, 3.14159]\n' if round_trip else ""
    path.write_text(CORRIDOR.replace("\n[world]", back + "\n[world]", 1))
    return path


class SimClock:
    """The newest sim time [s] the bus's clock carried, as a bystander sees it."""

    def __init__(self, bus):
        from zenav.common.protocol import messages
        from zenav.common.protocol.codec import decode
        from zenav.common.protocol.topics import TOPICS

        self.s = 0.0

        def on(raw: bytes) -> None:
            self.s = max(self.s, messages.stamp_ns(decode(raw, TOPICS["clock"].msgtype)) * 1e-9)

        bus.subscribe("clock", on)

    def wait_for(self, sim_s: float, timeout_s: float, proc=None) -> bool:
        """True once sim time reaches `sim_s`; False after `timeout_s` wall or when `proc` ended."""
        deadline = time.monotonic() + timeout_s
        while self.s < sim_s:
            if time.monotonic() > deadline or (proc is not None and proc.poll() is not None):
                return False
            time.sleep(0.02)
        return True
