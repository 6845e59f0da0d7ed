"""The bench's deliveries per tick and CPU per delivery, from the processes' stats."""

from __future__ import annotations

import pytest
from zenav.processes.tools.bench.deliveries import deliveries_block, delivery_figures
from zenav.processes.tools.bench.report import table


def test_deliveries_per_tick_and_cpu_per_delivery_from_the_stats_and_the_cpu():
    stats = {"sim": {"ticks": 600, "deliveries": {"cmd_vel": 600, "goal_pose": 1}},
             "mapper": {"deliveries": {"scan": 100, "estimate/ekf": 100, "clock": 0}},
             "supervisor": {"outcome": "arrived"}}  # no count: left out
    procs = {"sim": {"cpu_s_per_sim_s": 0.12}, "mapper": {"cpu_s_per_sim_s": None}}
    d = delivery_figures(stats, procs)
    assert set(d) == {"sim", "mapper"}
    assert d["sim"]["per_tick"] == pytest.approx(601 / 600)
    # 0.12 CPU s per sim s over 60.1 deliveries per sim s
    assert d["sim"]["cpu_us_per_delivery"] == pytest.approx(1e6 * 0.12 / (60 * 601 / 600))
    assert d["mapper"]["by_topic"] == {"estimate/ekf": pytest.approx(1 / 6), "scan": pytest.approx(1 / 6)}
    assert d["mapper"]["cpu_us_per_delivery"] is None
    assert delivery_figures({"mapper": stats["mapper"]}, procs) == {}  # no ticks, no rate


def test_the_block_spreads_runs_and_shares_the_cpu_beyond_work_over_the_deliveries():
    runs = [{"deliveries": {"sim": {"per_tick": 1.0, "cpu_us_per_delivery": 100.0},
                            "mapper": {"per_tick": 0.5, "cpu_us_per_delivery": 300.0}}},
            {"deliveries": {"sim": {"per_tick": 1.0, "cpu_us_per_delivery": 140.0},
                            "mapper": {"per_tick": 0.5, "cpu_us_per_delivery": 200.0}}}]
    block = deliveries_block(runs, {"pipeline_cpu_ms_per_tick": 6.0, "work_ms_per_tick": 3.0})
    assert block["per_tick_all"]["median"] == pytest.approx(1.5)
    assert block["by_process"]["sim"]["cpu_us_per_delivery"]["median"] == pytest.approx(120.0)
    assert block["beyond_work_us_per_delivery"] == pytest.approx(2000.0)  # 3 ms over 1.5 deliveries
    assert "beyond_work_us_per_delivery" not in deliveries_block(runs, None)


def test_the_table_prints_the_deliveries():
    def s(v):
        return {"min": v, "median": v, "max": v, "values": [v]}

    res = {"machine": {"cpu": "x", "cores": 2, "load_avg_at_start": [0.5]}, "pipeline": {}, "ops": {},
           "targets": [], "bench_wall_s": 1.0,
           "deliveries": {"by_process": {"mapper": {"per_tick": s(0.5), "cpu_us_per_delivery": s(300.0)}},
                          "per_tick_all": s(0.5), "beyond_work_us_per_delivery": 2000.0}}
    out = table(res)
    assert "zenoh deliveries per sim tick (recorded runs): all 0.50" in out
    assert "mapper: 0.50  [0.50 .. 0.50] per tick, 300  [300 .. 300] us of its CPU per delivery" in out
    assert "2000 us per delivery" in out
