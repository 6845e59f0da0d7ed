"""Running a sweep's runs here: each an ordinary `zenav run` child (its own port, its own namespace),
as many at once as the cores allow.

JOB_CORES: one run at a time per two cores. A lockstep run hands each tick along one chain (sim ->
estimator -> controller -> sim) with the mapper and planner working beside it: `zenav bench` puts it
at 0.51 CPU s per sim s at 2.81x real time, about 1.4 cores alone. Each run's CPU seconds (its processes, from wait4) per wall second are
recorded as cores_busy in sweep.json, so the rule can be checked on the machine at hand.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from zenav.processes.tools.sweep.plan import Run, command, read_complete

JOB_CORES = 2
POLL_S = 0.2


def default_jobs() -> int:
    return max(1, (os.cpu_count() or 1) // JOB_CORES)


def execute(run: Run, run_dir: Path, sets: tuple[str, ...], namespace: str, timeout_s: float,
            live: dict | None = None) -> dict:
    """One run into run_dir: {rc, wall_s, cpu_s (the run's processes, user + system), complete}.
    rc < 0: the supervisor died of that signal; rc 124: it ran past timeout_s and was stopped."""
    from zenav.common.runtime.spawn import start

    os.environ.setdefault("RERUN_ANALYTICS", "0")
    run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with open(run_dir.parent / f"{run.run_id}.log", "w") as log:  # the run folder is emptied at start
        proc = start(command(run, run_dir, sets, namespace), log)
    if live is not None:
        live[run.run_id] = proc
    timed_out = False
    while True:
        # wait4: the rusage includes the pipeline processes the supervisor waited for
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if not timed_out and time.monotonic() - t0 > timeout_s:
            timed_out = True
            proc.send_signal(signal.SIGINT)
        time.sleep(POLL_S)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if live is not None:
        live.pop(run.run_id, None)
    return {"rc": 124 if timed_out else proc.returncode, "wall_s": round(time.monotonic() - t0, 2),
            "cpu_s": round(usage.ru_utime + usage.ru_stime, 2),
            "complete": read_complete(run_dir) is not None}


class LocalExecutor:
    """Runs on a thread pool of `jobs` workers, each waiting on one `zenav run` child."""

    def __init__(self, jobs: int | None = None):
        self.jobs = jobs or default_jobs()
        self.live: dict = {}
        self.lock = threading.Lock()

    def describe(self) -> dict:
        return {"kind": "local", "jobs": self.jobs, "cores": os.cpu_count(),
                "rule": f"1 run at a time per {JOB_CORES} cores (a lockstep run keeps about {JOB_CORES} busy)"
                        if self.jobs == default_jobs() else "--jobs"}

    def run_all(self, runs: list[Run], out: Path, sets: tuple[str, ...], tag: str, timeout_s: float,
                on_done: Callable[[Run, dict], None]) -> None:
        def one(run: Run) -> None:
            result = execute(run, out / run.run_id, sets, run.namespace(tag), timeout_s, self.live)
            with self.lock:
                on_done(run, dict(result, attempts=1))

        with ThreadPoolExecutor(self.jobs) as pool:
            try:
                for f in [pool.submit(one, r) for r in runs]:
                    f.result()
            except KeyboardInterrupt:
                pool.shutdown(wait=False, cancel_futures=True)
                self.stop()
                raise

    def stop(self) -> None:
        """SIGINT every run still going: each finishes its recordings and its summary says interrupted."""
        for proc in list(self.live.values()):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
