"""CPU time and memory of the supervisor and its children, read from /proc while a run goes on."""

from __future__ import annotations

import os
import re
import threading
import time
from collections import defaultdict
from pathlib import Path


def _clk_tck() -> int:
    return os.sysconf("SC_CLK_TCK")


def children(pid: int) -> list[int]:
    """The pids of pid's children, over all its threads."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            out += [int(x) for x in task.read_text().split()]
        except OSError:
            pass
    return out


def proc_sample(pid: int, full: bool = True) -> dict | None:
    """cpu_s (utime + stime), rss_mb, hwm_mb and the process name (`-m zenav.processes.X` -> X) of
    pid; `full`: also pss_mb and the CPU by thread group ("threads"), which cost ~40x as much to
    read (smaps_rollup walks the process's page tables, under its memory map's lock)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()
    cpu = (int(fields[11]) + int(fields[12])) / _clk_tck()  # utime, stime: fields 14, 15 of stat
    mem = {k: int(v.split()[0]) / 1024 for k, v in
           (line.split(":", 1) for line in status.splitlines() if line.startswith(("VmHWM", "VmRSS")))}
    name = next((c.decode().split(".")[-1] for c, prev in zip(cmd[1:], cmd) if prev == b"-m"), None)
    if name is None:
        return None  # not one of ours (a helper a library spawned, or a zombie)
    out = {"name": name, "cpu_s": cpu, "rss_mb": mem.get("VmRSS", 0.0), "hwm_mb": mem.get("VmHWM", 0.0)}
    if full:
        out.update(pss_mb=pss_mb(pid), threads=thread_cpu(pid))
    return out


def pss_mb(pid: int) -> float:
    """The process's proportional set size [MB]: its private pages, plus each page it shares with
    others divided by how many map it (so the six processes' shared libraries count once in a sum,
    which their RSS counts six times); 0 where smaps_rollup cannot be read."""
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0.0


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds by thread group: the Python main thread, the other Python threads (zenoh's
    subscriber callbacks that are not inline run on them), and native threads by name without
    their number (zenoh's app- runtime, which runs the inline callbacks too, and its tx-/rx-/acc-
    where ZENOH_RUNTIME keeps them apart; Rerun's batcher and writer)."""
    out: dict[str, float] = defaultdict(float)
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            comm = (task / "comm").read_text().strip()
            stat = (task / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if task.name == str(pid):
            group = "python main thread"
        elif comm == "python" or comm.startswith("python"):
            group = "python other threads (indirect zenoh callbacks, BLAS)"
        else:
            group = re.sub(r"\d+$", "", comm)
        out[group] += (int(fields[11]) + int(fields[12])) / _clk_tck()
    return dict(out)


class ProcSampler(threading.Thread):
    """Samples the supervisor and its children every `period_s`, and their PSS and threads every
    `full_every`-th time; keeps the timeline.

    A full pass over a run's six processes costs ~16 ms of CPU (30 ms wall) on the 2-core build
    machine, a cheap one ~0.4 ms: every 0.2 s that was ~8 % of a core beside the run it measures, in
    bursts that stalled the pipeline's ticks (VmHWM is the kernel's own peak of each RSS, so the cheap
    samples lose nothing there; the PSS peak is sampled once a second)."""

    def __init__(self, pid: int, period_s: float = 0.2, full_every: int = 5):
        super().__init__(daemon=True)
        self.pid, self.period_s, self.full_every = pid, period_s, full_every
        self.timeline: list[tuple[float, dict[str, dict]]] = []
        self.pids: dict[str, int] = {}
        self.done = threading.Event()

    def run(self) -> None:
        n = 0
        while not self.done.is_set():
            now = time.monotonic()
            snap = {}
            full, n = n % self.full_every == 0, n + 1
            for pid in [self.pid] + children(self.pid):
                s = proc_sample(pid, full)
                if s is not None:
                    snap[s["name"]] = s
                    self.pids[s["name"]] = pid
            if snap:
                self.timeline.append((now, snap))
            self.done.wait(self.period_s)

    def cpu_between(self, name: str, t_a: float, t_b: float, thread: str | None = None) -> float | None:
        """CPU seconds `name` (or one of its thread groups) used between wall times t_a and t_b,
        from the samples inside, scaled to the whole interval."""
        pts = [(t, s[name]["cpu_s"] if thread is None else s[name]["threads"].get(thread, 0.0))
               for t, s in self.timeline if name in s and (thread is None or "threads" in s[name])]
        inside = [p for p in pts if t_a <= p[0] <= t_b]
        if len(inside) < 2:
            return None
        (ta, ca), (tb, cb) = inside[0], inside[-1]
        return (cb - ca) * (t_b - t_a) / (tb - ta) if tb > ta else None

    def memory_together(self) -> dict[str, float]:
        """All sampled processes together: the sum of their peak RSS (what each alone held at most,
        shared libraries counted in every process) and the peak over time of their summed PSS (the
        memory they held at once, shared pages counted once)."""
        peaks: dict[str, float] = {}
        pss = [0.0]
        for _, snap in self.timeline:
            for name, smp in snap.items():
                peaks[name] = max(peaks.get(name, 0.0), smp["hwm_mb"])
            if any("pss_mb" in smp for smp in snap.values()):
                pss.append(sum(smp.get("pss_mb", 0.0) for smp in snap.values()))
        return {"summed_peak_rss_mb": round(sum(peaks.values()), 1), "peak_summed_pss_mb": round(max(pss), 1)}

    def last(self, name: str, full: bool = False) -> dict | None:
        """The latest sample of process `name` (`full`: the latest with its PSS and threads), or
        None when there is none."""
        for _, s in reversed(self.timeline):
            if name in s and (not full or "threads" in s[name]):
                return s[name]
        return None
