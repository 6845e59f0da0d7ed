"""py-spy on a running pipeline: one sampler per process once it ticks, and the collapsed stacks
reduced to the top self and inclusive frames per process."""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from collections import Counter
from pathlib import Path

from zenav.common.protocol.clock import CLOCK_HZ
from zenav.processes.tools.bench.procfs import children, proc_sample

# leaf frames of a blocked thread (Thread.run's leaf is zenoh's native channel receive)
WAIT_FRAMES = ("Condition.wait (", "Event.wait (", "Thread.run (", "sleep (", "Thread._wait_for_tstate_lock (")
INCLUSIVE_SKIP = ("<module>", "_bootstrap", "Thread.run", "runpy", "main (")


def start_py_spy(py_spy: str, sup_pid: int, observer, duration_s: float, out: Path):
    """Once the observer hears the first clock: py-spy record, one per process, for duration_s."""
    deadline = time.monotonic() + 120
    while not observer.clock and time.monotonic() < deadline:
        time.sleep(0.05)
    spies = []
    for pid in [sup_pid] + children(sup_pid):
        s = proc_sample(pid, full=False)  # its name
        if s is None:
            continue
        spies.append(subprocess.Popen(
            [py_spy, "record", "--pid", str(pid), "--rate", "100", "--nonblocking", "--format", "raw",
             "--duration", str(max(1, int(duration_s))), "--output", str(out / f"{s['name']}.pyspy.txt")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    return spies


def collect_profiles(out: Path, procs: dict, keep_profiles: Path | None) -> dict:
    """profile_summary of each process's stacks in `out`, copied to keep_profiles when given."""
    profiles = {}
    for f in sorted(out.glob("*.pyspy.txt")):
        name = f.name.removesuffix(".pyspy.txt")
        # py-spy sees Python threads only: their CPU is what its shares divide
        threads = procs.get(name, {}).get("threads_cpu_s_per_sim_s", {})
        cpu = sum(v for g, v in threads.items() if g.startswith("python"))
        profiles[name] = profile_summary(f, cpu * 1e3 / CLOCK_HZ if cpu else None)
        if keep_profiles is not None:
            keep_profiles.mkdir(parents=True, exist_ok=True)
            shutil.copy(f, keep_profiles / f.name)
    return profiles


def profile_summary(raw_path: Path, cpu_ms_per_tick: float | None = None, top: int = 12) -> dict:
    """py-spy raw (collapsed) stacks -> samples, top self and inclusive frames (file:line dropped) as
    [frame, % of the process's busy samples, ms per tick]: the share times the process's measured
    CPU ms per tick (py-spy counts a runnable thread as busy, so shares, not its counts, are used)."""
    self_c, incl = Counter(), Counter()
    total = waiting = no_python = 0
    if not raw_path.exists():
        return {"samples": 0}
    for line in raw_path.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not n.isdigit():
            continue
        frames = [re.sub(r":\d+\)$", ")", f) for f in stack.split(";")
                  if f and not f.startswith(("process ", "thread "))]
        if not frames:
            no_python += int(n)  # a thread py-spy caught without any Python frame (native only)
            continue
        if frames[-1].startswith(WAIT_FRAMES):
            waiting += int(n)  # blocked (lock, event, zenoh's channel): no CPU, whatever py-spy thought
            continue
        total += int(n)
        self_c[frames[-1]] += int(n)
        for f in set(frames):
            incl[f] += int(n)

    def pct(c):
        return [[f, round(100 * k / total, 1), None if cpu_ms_per_tick is None else round(cpu_ms_per_tick * k / total, 3)]
                for f, k in c.most_common(top)]

    incl_top = Counter({f: k for f, k in incl.items() if not any(s in f for s in INCLUSIVE_SKIP)})
    return {"samples": total, "waiting_samples": waiting, "no_python_frame_samples": no_python, "cpu_ms_per_tick": cpu_ms_per_tick, "self_pct": pct(self_c),
            "inclusive_pct": pct(incl_top)}
