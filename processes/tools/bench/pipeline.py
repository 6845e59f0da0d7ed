"""The pipeline under the bench: `zenav run` on `default` with an observer on its bus and a /proc
sampler beside it; real-time factors, tick latency, each process's CPU per sim second and peak
memory, and the realtime soak."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from zenav.common.errors import CodecError, MessageRejected
from zenav.common.protocol import messages
from zenav.common.protocol.clock import DT_S, ns_to_tick
from zenav.common.protocol.codec import decode
from zenav.common.protocol.topics import TOPICS
from zenav.processes.tools import REPO
from zenav.processes.tools.bench.deliveries import delivery_figures
from zenav.processes.tools.bench.hops import bus_open_retry
from zenav.processes.tools.bench.procfs import ProcSampler
from zenav.processes.tools.bench.pyspy import collect_profiles, start_py_spy
from zenav.processes.tools.bench.stats import dist, get, safe, spread


class TickObserver:
    """Subscribes to clock and cmd_vel of a run; first-arrival monotonic time per tick."""

    def __init__(self, bus):
        self.clock: dict[int, float] = {}
        self.cmd: dict[int, float] = {}
        self.lock = threading.Lock()
        bus.subscribe("clock", self._on("clock", self.clock), inline=True)
        bus.subscribe("cmd_vel", self._on("cmd_vel", self.cmd), inline=True)

    def _on(self, name: str, into: dict):
        msgtype = TOPICS[name].msgtype

        def cb(raw: bytes) -> None:
            t = time.monotonic()
            try:
                k = ns_to_tick(messages.stamp_ns(decode(raw, msgtype)))
            except (CodecError, MessageRejected, AttributeError):
                return
            with self.lock:
                into.setdefault(k, t)
        return cb

    def figures(self, realtime: bool = False) -> dict:
        """Ticks heard, missing ticks, steady RTF, tick latency and period [ms]; with realtime, how
        far behind schedule the clocks came."""
        with self.lock:
            clock, cmd = dict(self.clock), dict(self.cmd)
        if len(clock) < 2:
            return {"ticks": len(clock)}
        ks = sorted(clock)
        lat = [1e3 * (cmd[k] - clock[k]) for k in ks if k in cmd]
        periods = [1e3 * (clock[b] - clock[a]) for a, b in zip(ks, ks[1:]) if b == a + 1]
        span = clock[ks[-1]] - clock[ks[0]]
        return {"ticks": len(ks), "first_tick": ks[0], "last_tick": ks[-1], "missing_ticks": ks[-1] - ks[0] + 1 - len(ks),
                "t_first": clock[ks[0]], "t_last": clock[ks[-1]],
                "steady_rtf": (ks[-1] - ks[0]) * DT_S / span if span > 0 else None,
                "tick_latency_ms": dist(lat), "tick_period_ms": dist(periods), **(self._schedule(ks, clock) if realtime else {})}

    @staticmethod
    def _schedule(ks: list[int], clock: dict) -> dict:
        """Realtime: how far each clock came behind the 60 Hz schedule set by the earliest one; a tick
        more than one period behind is late (the sim then catches up, so none is skipped)."""
        behind = np.array([clock[k] - clock[ks[0]] - (k - ks[0]) * DT_S for k in ks])
        behind -= behind.min()
        return {"behind_schedule_ms": dist(1e3 * behind), "late_ticks": int((behind > DT_S).sum())}


def run_pipeline(workdir: Path, record: bool, extra: list[str] = (), py_spy: str | None = None,
                 profile_s: float = 0.0, realtime: bool = False, keep_profiles: Path | None = None,
                 on_recording=None) -> dict:
    """One `zenav run` on default with a bench observer on its bus and a /proc sampler;
    on_recording(run folder) is called before the folder is removed."""
    from zenav.common.runtime.spawn import free_port

    out = Path(tempfile.mkdtemp(prefix="run-", dir=workdir))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cmd = [sys.executable, "-m", "zenav.processes.supervisor", "run", "--scenario", "default", "--out", str(out),
           "--quiet", "--listen", endpoint, *extra]
    if not record:
        cmd.append("--no-record")
    if realtime:
        cmd.append("--realtime")
    t_start = time.monotonic()
    sup, sampler, observer, spies, log = _watch(cmd, endpoint, py_spy, profile_s, out)
    wall = time.monotonic() - t_start
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    fig = observer.figures(realtime)
    res = {"record": record, "realtime": realtime, "exit_code": sup.returncode, "outcome": summary.get("outcome"),
           "sim_time_s": summary.get("sim_time_s"), "summary_rtf": summary.get("realtime_factor"),
           "supervisor_wall_s": summary.get("wall_time_s"), "bench_wall_s": wall,
           "startup_s": fig["t_first"] - t_start if "t_first" in fig else None,
           # the sim's own measure (clock k sent -> cmd_vel k held, its perf_counter), recorded runs only
           "sim_tick_latency_ms": get(summary, "process_stats", "sim", "tick_latency_ms"),
           # realtime: the sim's own measure of how far behind schedule its clocks went out
           "sim_behind_schedule_ms": get(summary, "process_stats", "sim", "behind_schedule_ms"),
           "sim_late_ticks": get(summary, "process_stats", "sim", "late_ticks"),
           # lockstep: the sim's tick latency by the tick's place in the map period, and what each
           # process's ticks waited on (by the input that came last), recorded runs only
           "sim_tick_latency_by_phase_ms": get(summary, "process_stats", "sim", "tick_latency_by_phase_ms"),
           "waits": {n: s["waits"] for n, s in (summary.get("process_stats") or {}).items()
                     if isinstance(s, dict) and s.get("waits")},
           **{k: v for k, v in fig.items() if not k.startswith("t_")}}
    if sup.returncode not in (0, 1) or "t_first" not in fig:
        res["log_tail"] = log[-2000:]
    res["processes"] = _process_figures(sampler, fig)
    res["memory_together"] = sampler.memory_together()
    res["deliveries"] = delivery_figures(summary.get("process_stats") or {}, res["processes"])
    if spies:
        res["profile"] = collect_profiles(out, res["processes"], keep_profiles)
    if on_recording is not None and summary:
        res["work"] = safe(lambda: on_recording(out))
    shutil.rmtree(out, ignore_errors=True)
    return res


def _watch(cmd: list[str], endpoint: str, py_spy: str | None, profile_s: float, out: Path):
    """Run the supervisor `cmd` to its end, sampled from /proc and observed on its bus (and by
    py-spy when asked): (supervisor, sampler, observer, py-spy processes, supervisor's log)."""
    env = dict(os.environ, RERUN_ANALYTICS="0")
    sup = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sampler = ProcSampler(sup.pid)
    sampler.start()
    bus = None
    spies: list[subprocess.Popen] = []
    try:
        bus = bus_open_retry([endpoint], 60.0)
        observer = TickObserver(bus)
        if py_spy and profile_s > 0:
            spies = start_py_spy(py_spy, sup.pid, observer, profile_s, out)
        log, _ = sup.communicate(timeout=600)
    finally:
        sampler.done.set()
        sampler.join()
        if sup.poll() is None:
            sup.kill()
            sup.wait()
        for s in spies:
            try:
                s.wait(30)
            except subprocess.TimeoutExpired:
                s.kill()
                s.wait()
        if bus is not None:
            bus.close()
    return sup, sampler, observer, spies, log


def _process_figures(sampler: ProcSampler, fig: dict) -> dict:
    """Per process: CPU in all, CPU per sim second between the first and last clock (and by thread
    group), peak memory."""
    procs = {}
    sim_s = (fig["last_tick"] - fig["first_tick"]) * DT_S if "t_first" in fig else 0
    for name in sorted({n for _, s in sampler.timeline for n in s}):
        last = sampler.last(name)
        steady = sampler.cpu_between(name, fig["t_first"], fig["t_last"]) if sim_s else None
        procs[name] = {"cpu_s_total": last["cpu_s"], "peak_rss_mb": last["hwm_mb"],
                       "cpu_s_per_sim_s": steady / sim_s if steady is not None and sim_s else None}
        if steady and sim_s:
            full = sampler.last(name, full=True) or {}
            groups = {g: sampler.cpu_between(name, fig["t_first"], fig["t_last"], g) for g in full.get("threads", {})}
            procs[name]["threads_cpu_s_per_sim_s"] = {g: round(v / sim_s, 4) for g, v in
                                                      sorted(groups.items(), key=lambda kv: -(kv[1] or 0)) if v and v > 0}
    return procs


def realtime_soak(workdir: Path, seconds: float) -> dict:
    """--realtime for `seconds` of sim time (slow cruise so the goal is not reached first): ticks
    published more than one period behind the wall clock count as missed."""
    return run_pipeline(workdir, record=True, realtime=True,
                        extra=["--set", f"time_limit_s={seconds}", "--set", "controller.cruise_speed_mps=0.05"])


def pipeline_block(runs: list[dict]) -> dict:
    """Spreads over repeated runs of one mode: RTFs, start-up, tick latency, CPU and memory per
    process, and the RTF the CPU use would allow on this machine's cores."""
    keys = ("steady_rtf", "summary_rtf", "startup_s", "bench_wall_s", "sim_time_s")
    out = {k: spread([r.get(k) for r in runs]) for k in keys}
    out["tick_latency_p50_ms"] = spread([r.get("tick_latency_ms", {}).get("p50") for r in runs])
    out["tick_latency_p99_ms"] = spread([r.get("tick_latency_ms", {}).get("p99") for r in runs])
    out["tick_period_p50_ms"] = spread([r.get("tick_period_ms", {}).get("p50") for r in runs])
    out["sim_tick_latency_p50_ms"] = spread([get(r, "sim_tick_latency_ms", "p50") for r in runs])
    out["sim_tick_latency_p99_ms"] = spread([get(r, "sim_tick_latency_ms", "p99") for r in runs])
    names = sorted({n for r in runs for n in r.get("processes", {})})
    out["processes"] = {n: {"cpu_s_per_sim_s": spread([r["processes"].get(n, {}).get("cpu_s_per_sim_s") for r in runs]),
                            "cpu_s_total": spread([r["processes"].get(n, {}).get("cpu_s_total") for r in runs]),
                            "peak_rss_mb": spread([r["processes"].get(n, {}).get("peak_rss_mb") for r in runs])}
                        for n in names}
    for k in ("summed_peak_rss_mb", "peak_summed_pss_mb"):
        out[k] = spread([r.get("memory_together", {}).get(k) for r in runs])
    total = [sum(r["processes"][n]["cpu_s_per_sim_s"] or 0 for n in r["processes"]) for r in runs]
    out["cpu_s_per_sim_s_all"] = spread(total)
    # load-independent: the RTF this CPU use allows on this many idle cores, were it spread perfectly
    out["rtf_bound_idle_cores"] = spread([os.cpu_count() / t if t else None for t in total])
    out["runs"] = runs
    return out
