"""`zenav bench --quick` runs the real pipeline twice (recording and not) and writes valid JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_quick_bench_writes_every_figure_and_the_targets(tmp_path):
    out = tmp_path / "bench.json"
    env = dict(os.environ, RERUN_ANALYTICS="0")
    result = subprocess.run([sys.executable, "-m", "zenav.processes.supervisor", "bench", "--quick", "--out", str(out),
                             "--time-limit-s", "5"], cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    res = json.loads(out.read_text())
    for label in ("record", "no_record"):
        p = res["pipeline"][label]
        assert p["steady_rtf"]["median"] > 0, p["runs"]
        assert p["tick_latency_p99_ms"]["median"] is not None
        assert {"sim", "estimator", "mapper", "planner", "controller", "supervisor"} <= set(p["processes"])
        run = p["runs"][0]
        assert run["missing_ticks"] == 0 and run["ticks"] >= 5 * 60
        assert run["processes"]["mapper"]["peak_rss_mb"] > 0
        together = run["memory_together"]  # shared libraries counted once in the PSS sum
        assert 0 < together["peak_summed_pss_mb"] < together["summed_peak_rss_mb"], together
    assert res["pipeline"]["no_record"]["runs"][0]["sim_time_s"] > 0  # zenav run --no-record's own summary
    assert res["sim_alone"]["bus_lockstep"]["rtf"]["median"] > 0
    assert set(res["hop_latency"]) == {"raw_64B", "raw_1500B", "codec_twist", "codec_scan"}
    assert all(h["p50_us"]["median"] > 0 for h in res["hop_latency"].values())
    assert not [k for k, v in res["ops"].items() if isinstance(v, dict) and "error" in v]
    assert len(res["targets"]) >= 5 and all("met" in t for t in res["targets"])
    assert "targets:" in result.stdout and "peak of the summed PSS" in result.stdout
    # deliveries per tick from each process's stats: the mapper takes its 10 Hz inputs alone
    d = res["deliveries"]
    assert {"sim", "estimator", "mapper", "planner", "controller"} <= set(d["by_process"])
    assert 0 < d["by_process"]["mapper"]["per_tick"]["median"] <= 0.5
    assert d["by_process"]["estimator"]["cpu_us_per_delivery"]["median"] > 0
    assert d["per_tick_all"]["median"] < 10
    assert "zenoh deliveries per sim tick" in result.stdout
    # where the lockstep ticks go: latency by map phase, and what each process waited on; the
    # controller's ticks wait mostly on the estimate (the chain), the planner's on the costmap
    rec = res["pipeline"]["record"]["runs"][0]
    assert set(rec["sim_tick_latency_by_phase_ms"]) == {str(p) for p in range(6)}
    waits = rec["waits"]
    assert {"estimator", "mapper", "planner", "controller"} <= set(waits)
    assert waits["controller"]["estimate/ekf"]["ticks"] > waits["controller"].get("plan", {"ticks": 0})["ticks"]
    assert "what the ticks waited on" in result.stdout and "tick latency by map phase" in result.stdout
