"""The bench's report: the machine, the targets against the medians, and the printed table."""

from __future__ import annotations

import math
import os
import platform
from pathlib import Path

from zenav.processes.tools.bench.stats import get
from zenav.processes.tools.bench.work import SIM_WORK_PARTS

TARGET_RTF = 20.0
TARGET_SHARE = 0.5
TARGET_TICK_P99_MS = 5.0
TARGET_MAP_GROWTH = 2.0
# the lockstep pipeline's second round of marks: shares measured in the same bench run, the p99 by
# the sim's clock, the memory of all processes with recording
TARGET_SHARE_2 = 0.30
TARGET_WORK_SHARE = 0.60
TARGET_TICK_P99_MS_2 = 8.0
TARGET_MEMORY_MB = 800.0


def machine() -> dict:
    """CPU model, core count, load average, Python and platform of this machine."""
    cpu = "unknown"
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "load_avg_at_start": list(os.getloadavg()),
            "python": platform.python_version(), "platform": platform.platform()}


def targets(res: dict) -> list[dict]:
    """The performance targets against the medians; where one is missed, by what factor."""
    out = []

    def add(name, measured, target, higher_is_better=True):
        if measured is None:
            out.append({"target": name, "measured": None, "goal": target, "met": False, "factor_short": None})
            return
        met = measured >= target if higher_is_better else measured <= target
        if higher_is_better:
            short = target / measured if measured > 0 else math.inf
        else:
            short = measured / target if target > 0 else measured
        out.append({"target": name, "measured": measured, "goal": target, "met": bool(met),
                    "factor_short": None if met else short})

    rtf = get(res, "pipeline", "record", "steady_rtf", "median")
    add("lockstep pipeline with recording, steady real-time factor (x)", rtf, TARGET_RTF)
    add("same, summary real-time factor incl. start-up (x)", get(res, "pipeline", "record", "summary_rtf", "median"),
        TARGET_RTF)
    add("pipeline share of the sim-alone ceiling", get(res, "pipeline", "share_of_ceiling"), TARGET_SHARE)
    rec = get(res, "pipeline", "record") or {}
    sim_own = get(rec, "sim_tick_latency_p99_ms", "median")  # the sim's own clock when it recorded one
    p99 = sim_own if sim_own is not None else get(rec, "tick_latency_p99_ms", "median")
    p99_name = f"tick latency p99, {'sim-measured' if sim_own is not None else 'observer'} (ms)"
    add(p99_name, p99, TARGET_TICK_P99_MS, False)
    add("second marks: share of the sim-alone ceiling", get(res, "pipeline", "share_of_ceiling"), TARGET_SHARE_2)
    bound = get(res, "work", "rtf_bound_work_only")
    add("second marks: share of the work-only bound", rtf / bound if rtf and bound else None, TARGET_WORK_SHARE)
    add(f"second marks: {p99_name}", p99, TARGET_TICK_P99_MS_2, False)
    # summed RSS counts the shared libraries once in every process; the summed PSS once in all
    add("second marks: memory of all processes with recording, summed peak RSS (MB)",
        get(rec, "summed_peak_rss_mb", "median"), TARGET_MEMORY_MB, False)
    add("second marks: memory of all processes with recording, peak summed PSS (MB)",
        get(rec, "peak_summed_pss_mb", "median"), TARGET_MEMORY_MB, False)
    growth = get(res, "ops", "mapper_growth_ms") or {}
    key = next((k for k in growth if k.startswith("growth_area")), None)
    add("mapper per-scan cost, 200 m over 40 m map (x)", get(growth, key, "median") if key else None,
        TARGET_MAP_GROWTH, False)
    if "realtime_soak" in res:
        soak = res["realtime_soak"]
        # late by the sim's own clock (the observer, a Python process beside six others, hears
        # some clocks late itself); missing by the observer (a tick never heard)
        late = soak.get("sim_late_ticks")
        add("realtime: late (by the sim's clock) or missing ticks over the soak",
            float((late if late is not None else soak.get("late_ticks", 0)) + soak.get("missing_ticks", 0)), 0, False)
    return out


def _mm(s, fmt=".2f"):
    """median [min .. max] of a spread, or n/a."""
    if not isinstance(s, dict) or s.get("median") is None:
        return "n/a"
    return f"{s['median']:{fmt}}  [{s['min']:{fmt}} .. {s['max']:{fmt}}]"


def _pipeline_lines(res: dict) -> list[str]:
    lines = []
    for label, p in res["pipeline"].items():
        if not isinstance(p, dict):
            continue
        lines += [f"pipeline ({label}): steady RTF {_mm(p['steady_rtf'])} x, summary RTF {_mm(p['summary_rtf'])} x, "
                  f"start-up {_mm(p['startup_s'], '.1f')} s",
                  f"  CPU s per sim s, all processes {_mm(p['cpu_s_per_sim_s_all'], '.3f')}: at most "
                  f"{_mm(p['rtf_bound_idle_cores'], '.1f')} x on {res['machine']['cores']} idle cores",
                  f"  tick latency (observer) p50 {_mm(p['tick_latency_p50_ms'])} ms, p99 {_mm(p['tick_latency_p99_ms'])} ms; "
                  f"(sim's own) p50 {_mm(p['sim_tick_latency_p50_ms'])} ms, p99 {_mm(p['sim_tick_latency_p99_ms'])} ms"]
        lines.append(f"  memory of all processes together: peak RSS summed {_mm(p['summed_peak_rss_mb'], '.0f')} MB "
                     f"(shared libraries in each), peak of the summed PSS {_mm(p['peak_summed_pss_mb'], '.0f')} MB")
        for n, q in p["processes"].items():
            lines.append(f"  {n:>11}: {_mm(q['cpu_s_per_sim_s'], '.3f')} CPU s / sim s, "
                         f"peak {_mm(q['peak_rss_mb'], '.0f')} MB")
            threads = p["runs"][0]["processes"].get(n, {}).get("threads_cpu_s_per_sim_s") if p["runs"] else None
            if threads:
                lines.append("               " + ", ".join(f"{g} {v:.3f}" for g, v in list(threads.items())[:4]))
    return lines


def _soak_and_work_lines(res: dict) -> list[str]:
    lines = []
    soak = res.get("realtime_soak")
    if isinstance(soak, dict) and "ticks" in soak:
        b, ob = soak.get("sim_behind_schedule_ms") or {}, soak.get("behind_schedule_ms") or {}
        lines.append(f"realtime soak: {soak['ticks']} ticks, {soak.get('missing_ticks')} missing; by the sim's clock "
                     f"{soak.get('sim_late_ticks')} late, behind schedule p50 {b.get('p50', math.nan):.1f} / p99 "
                     f"{b.get('p99', math.nan):.1f} / max {b.get('max', math.nan):.1f} ms; as the observer heard them "
                     f"{soak.get('late_ticks')} late (max {ob.get('max', math.nan):.1f} ms)")
    w = res.get("work")
    if isinstance(w, dict) and "by_process_ms_per_tick" in w:
        lines.append("each process's own work, no bus (recorded default run; CPU ms per sim tick): "
                     + ", ".join(f"{n} {v:.2f}" for n, v in w["by_process_ms_per_tick"].items())
                     + f"; all {w['work_ms_per_tick']:.2f} ms of the pipeline's "
                     + ("n/a" if w["pipeline_cpu_ms_per_tick"] is None else f"{w['pipeline_cpu_ms_per_tick']:.2f}")
                     + " ms (the rest: zenoh, wake-ups, the scheduler); the work alone allows "
                     + f"{w['rtf_bound_work_only']:.1f} x on {res['machine']['cores']} cores")
        sim = (w.get("detail") or {}).get("sim")
        if isinstance(sim, dict) and "step_ms" in sim:
            lines.append("  sim, its own loop on the run's recorded commands: " + ", ".join(
                f"{p} {sim[f'{p}_ms']:.2f}" for p in SIM_WORK_PARTS) + " (messages: encoded and written to MCAP)")
    return lines


def _delivery_lines(res: dict) -> list[str]:
    d = res.get("deliveries")
    if not isinstance(d, dict) or not d.get("by_process"):
        return []
    beyond = d.get("beyond_work_us_per_delivery")
    lines = [f"zenoh deliveries per sim tick (recorded runs): all {_mm(d['per_tick_all'])}"
             + ("" if beyond is None else f"; CPU beyond the processes' own work {beyond:.0f} us per delivery")]
    for n, q in d["by_process"].items():
        lines.append(f"  {n:>11}: {_mm(q['per_tick'])} per tick, {_mm(q['cpu_us_per_delivery'], '.0f')} us "
                     "of its CPU per delivery")
    return lines


def _wait_lines(res: dict) -> list[str]:
    """Where lockstep ticks go, from the first recorded run: the sim's tick latency by map phase
    (0: scan ticks; 3: planner ticks) and, per process, what its ticks waited on longest."""
    runs = get(res, "pipeline", "record", "runs") or []
    run = runs[0] if runs else {}
    lines = []
    phases = run.get("sim_tick_latency_by_phase_ms")
    if isinstance(phases, dict) and phases:
        lines.append("tick latency by map phase (sim's own, one recorded run; p50 / p99 ms): "
                     + ", ".join(f"{k}: {v['p50']:.1f} / {v['p99']:.1f}" for k, v in sorted(phases.items())))
    waits = run.get("waits") or {}
    if waits:
        lines.append("what the ticks waited on, by the input that came last (ticks, wall s waited, max ms):")
        for n, by in sorted(waits.items()):
            top = sorted(by.items(), key=lambda kv: -kv[1]["total_s"])[:3]
            lines.append(f"  {n:>11}: " + ", ".join(f"{t} {w['ticks']} ({w['total_s']:.2f} s, max {w['max_ms']:.0f})"
                                                  for t, w in top))
    return lines


def _bus_lines(res: dict) -> list[str]:
    share = res["pipeline"].get("share_of_ceiling")
    lines = [f"sim alone over the bus (ceiling): {_mm(get(res, 'sim_alone', 'bus_lockstep', 'rtf'), '.1f')} x "
             f"({_mm(get(res, 'sim_alone', 'bus_lockstep', 'tick_us'), '.0f')} us/tick); compute only "
             f"{_mm(get(res, 'sim_alone', 'compute_only', 'rtf'), '.1f')} x; "
             f"pipeline share {'n/a' if share is None else f'{100 * share:.1f} %'}"]
    for k, h in res.get("hop_latency", {}).items():
        lines.append(f"hop {k:>12} ({_mm(get(h, 'bytes'), '.0f')} B): p50 {_mm(get(h, 'p50_us'), '.0f')} us, "
                     f"p99 {_mm(get(h, 'p99_us'), '.0f')} us")
    return lines


def _ops_lines(ops: dict) -> list[str]:
    lines = [f"EKF step {_mm(get(ops, 'ekf_step_us', 'p50'), '.1f')} us, controller step "
             f"{_mm(get(ops, 'controller_step_us', 'p50'), '.1f')} us, inflation {_mm(get(ops, 'inflation_ms', 'p50'))} ms, "
             f"OMPL solve p50 {_mm(get(ops, 'ompl_solve_ms', 'p50'), '.1f')} ms",
             f"mapper on default, per scan: core {_mm(get(ops, 'mapper_default_ms', 'core_p50'), '.2f')} ms, "
             f"map+costmap messages {_mm(get(ops, 'mapper_default_ms', 'messages_p50'), '.2f')} ms",
             f"mapper per scan ({ops.get('mapper_method')}):"]
    for k, v in (ops.get("mapper_growth_ms") or {}).items():
        lines.append(f"  {k:>22}: {_mm(v, '.3f')}")
    for k, v in ops.items():
        if isinstance(v, dict) and "error" in v:
            lines.append(f"  {k}: ERROR {v['error']}")
    return lines


def _target_lines(res: dict) -> list[str]:
    lines = ["targets:"]
    for t in res["targets"]:
        verdict = "met" if t["met"] else (f"short by x{t['factor_short']:.2f}" if t.get("factor_short") else "not met")
        meas = "n/a" if t["measured"] is None else f"{t['measured']:.3g}"
        lines.append(f"  {'OK ' if t['met'] else 'GAP'} {t['target']}: {meas} (goal {t['goal']}) {verdict}")
    return lines


def _profile_lines(res: dict) -> list[str]:
    if "profile" not in res:
        return []
    lines = ["profile (py-spy, % of samples while ticking):"]
    for name, p in res["profile"]["by_process"].items():
        top = ", ".join(f"{f.split(' (')[0]} {v}%" + ("" if ms is None else f" {ms:.2f} ms")
                        for f, v, ms in p.get("inclusive_pct", [])[:6])
        per_tick = p.get("cpu_ms_per_tick")
        lines.append(f"  {name:>11} ({p.get('samples', 0)} samples, "
                     f"{'n/a' if per_tick is None else f'{per_tick:.2f}'} CPU ms/tick): {top}")
    return lines


def table(res: dict) -> str:
    """The bench's figures as the printed table: median [min .. max] over repeats."""
    lines = [f"zenav bench on {res['machine']['cpu']} ({res['machine']['cores']} cores, load "
             f"{res['machine']['load_avg_at_start'][0]:.1f}), median [min .. max] over repeats"]
    lines += _pipeline_lines(res) + _soak_and_work_lines(res) + _delivery_lines(res) + _wait_lines(res)
    lines += _bus_lines(res)
    lines += _ops_lines(res["ops"])
    lines += _target_lines(res) + _profile_lines(res)
    lines.append(f"bench wall time {res['bench_wall_s']:.0f} s")
    return "\n".join(lines)
