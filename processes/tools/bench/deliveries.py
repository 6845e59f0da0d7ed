"""zenoh deliveries per sim tick of each process (what its subscriptions received, from its
<name>.stats.json) and the CPU per delivery: the process's steady CPU per sim second over the
deliveries it received per sim second, all its work included (an upper bound on what a delivery
costs); and, across the processes, the CPU beyond their own work (`work`) per delivery."""

from __future__ import annotations

from zenav.common.protocol.clock import CLOCK_HZ
from zenav.processes.tools.bench.stats import get, spread


def delivery_figures(process_stats: dict, processes: dict) -> dict:
    """Per process that counted its deliveries: deliveries per tick (in all and by topic) and CPU
    [us] per delivery. `process_stats`: the summary's (each <name>.stats.json; the sim's holds the
    ticks); `processes`: the bench's per-process figures (`cpu_s_per_sim_s`)."""
    ticks = get(process_stats, "sim", "ticks")
    if not ticks:
        return {}
    out = {}
    for name, stats in sorted(process_stats.items()):
        counts = stats.get("deliveries") if isinstance(stats, dict) else None
        if not isinstance(counts, dict):
            continue
        per_tick = sum(counts.values()) / ticks
        cpu = get(processes, name, "cpu_s_per_sim_s")
        out[name] = {"per_tick": per_tick,
                     "by_topic": {t: n / ticks for t, n in sorted(counts.items()) if n},
                     "cpu_us_per_delivery": 1e6 * cpu / (per_tick * CLOCK_HZ) if cpu and per_tick else None}
    return out


def deliveries_block(runs: list[dict], work: dict | None) -> dict:
    """Spreads over the recorded runs: deliveries per tick and CPU per delivery by process, their
    total per tick, and the pipeline's CPU beyond the processes' own work per delivery."""
    names = sorted({n for r in runs for n in r.get("deliveries", {})})
    by = {n: {k: spread([get(r, "deliveries", n, k) for r in runs]) for k in ("per_tick", "cpu_us_per_delivery")}
          for n in names}
    total = spread([sum(d["per_tick"] for d in r["deliveries"].values()) if r.get("deliveries") else None
                    for r in runs])
    out = {"by_process": by, "per_tick_all": total}
    spent, own = get(work, "pipeline_cpu_ms_per_tick"), get(work, "work_ms_per_tick")
    if spent and own is not None and total["median"]:
        out["beyond_work_us_per_delivery"] = 1e3 * (spent - own) / total["median"]
    return out
