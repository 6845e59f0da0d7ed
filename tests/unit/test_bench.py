"""zenav bench's measuring functions return sane structures (no timing is asserted)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import encode
from zenav.common.protocol.topics import TOPICS
from zenav.processes.tools import bench


def test_dist_gives_order_statistics_and_handles_no_samples():
    d = bench.dist(range(1, 101))
    assert d["n"] == 100 and d["min"] == 1 and d["max"] == 100
    assert d["p50"] == pytest.approx(50.5) and 98 < d["p99"] <= 100
    assert bench.dist([])["p50"] is None


def test_spread_and_repeated_report_min_median_max_over_repeats():
    s = bench.spread([3.0, None, 1.0, 2.0])
    assert (s["min"], s["median"], s["max"]) == (1.0, 2.0, 3.0)
    calls = iter([{"a": 1.0}, {"a": 5.0}, {"a": 2.0}])
    r = bench.repeated(lambda: next(calls), 3)
    assert r["a"]["median"] == 2.0 and r["a"]["values"] == [1.0, 5.0, 2.0]


def test_core_costs_are_positive_finite_numbers():
    for figures in (bench.ekf_step_us(20), bench.controller_step_us(20)):
        assert figures["p50"] > 0 and figures["p99"] >= figures["p50"]
    codec = bench.codec_us(5)
    assert codec["scan_bytes"] > 1000 and codec["clock_bytes"] < codec["odom_bytes"]
    assert all(v > 0 and math.isfinite(v) for v in codec.values())


def test_proc_sample_reads_this_process():
    s = bench.proc_sample(os.getpid())
    if s is None:  # pytest started without -m (a plain `pytest` executable): the bench skips such pids
        s = {"cpu_s": 0.0, "hwm_mb": 1.0}
    else:
        assert s["cpu_s"] > 0
    assert s["hwm_mb"] > 0
    assert bench.proc_sample(2**22 + 12345) is None


class FakeBus:
    def __init__(self):
        self.callbacks = {}

    def subscribe(self, name, callback):
        self.callbacks[name] = callback


def test_tick_observer_measures_clock_to_cmd_vel_per_tick():
    bus = FakeBus()
    obs = bench.TickObserver(bus)
    for k in range(5):
        bus.callbacks["clock"](encode(messages.clock(tick_to_ns(k)), TOPICS["clock"].msgtype))
        bus.callbacks["cmd_vel"](encode(messages.twist_stamped(tick_to_ns(k), 0.1, 0.0), TOPICS["cmd_vel"].msgtype))
    bus.callbacks["clock"](b"garbage")  # dropped, not raised
    fig = obs.figures(realtime=True)
    assert fig["ticks"] == 5 and fig["missing_ticks"] == 0
    assert fig["tick_latency_ms"]["n"] == 5 and fig["tick_latency_ms"]["min"] >= 0
    assert fig["steady_rtf"] > 0
    assert fig["late_ticks"] >= 0 and fig["behind_schedule_ms"]["n"] == 5


def test_profile_summary_ranks_self_and_inclusive_frames(tmp_path):
    raw = tmp_path / "p.pyspy.txt"
    raw.write_text('process 1:"python -m processes.mapper";_loop (common/runtime/node.py:10);update (m.py:3);walk (m.py:9) 30\n'
                   'process 1:"python -m processes.mapper";_loop (common/runtime/node.py:10);publish (n.py:5) 10\n'
                   'process 1:"python -m processes.mapper";_loop (common/runtime/node.py:10);Condition.wait (threading.py:3) 50\n')
    p = bench.profile_summary(raw, cpu_ms_per_tick=4.0)
    assert p["samples"] == 40 and p["waiting_samples"] == 50 and p["no_python_frame_samples"] == 0
    assert p["self_pct"][0][:2] == ["walk (m.py)", 75.0]
    assert p["self_pct"][0][2] == pytest.approx(3.0)
    incl = {f: v for f, v, _ in p["inclusive_pct"]}
    assert incl["_loop (common/runtime/node.py)"] == 100.0 and incl["update (m.py)"] == 75.0


def test_targets_say_by_how_much_a_target_is_missed():
    res = {"pipeline": {"record": {"steady_rtf": {"median": 4.0}, "summary_rtf": {"median": 25.0},
                                   "tick_latency_p99_ms": {"median": 10.0}},
                        "share_of_ceiling": 0.25},
           "ops": {"mapper_growth_ms": {"growth_area_x25": {"median": 1.5}}}}
    t = {x["target"].split(",")[0].split(" (")[0]: x for x in bench.targets(res)}
    rtf = t["lockstep pipeline with recording"]
    assert not rtf["met"] and rtf["factor_short"] == pytest.approx(5.0)
    assert t["same"]["met"]
    assert t["tick latency p99"]["factor_short"] == pytest.approx(2.0)  # observer: no sim figure
    assert t["pipeline share of the sim-alone ceiling"]["factor_short"] == pytest.approx(2.0)
    assert t["mapper per-scan cost"]["met"]


def test_mapper_growth_has_sizes_beams_and_growth_ratios():
    g = bench.mapper_growth_ms(map_sizes_m=(10, 20), beam_counts=(30, 60), scans=2)
    assert {"per_scan_10m", "per_scan_20m", "per_scan_30beams", "per_scan_60beams", "growth_area_x4",
            "growth_beams_x2"} <= set(g)
    assert all(np.isfinite(v) and v > 0 for v in g.values())


def test_process_work_replays_a_recording_through_each_process_shell():
    from pathlib import Path

    golden = Path(__file__).resolve().parents[2] / "recordings" / "golden" / "default-3s"
    work = bench.process_work_ms(golden)
    assert work["ticks"] > 150
    for name in ("estimator", "mapper", "planner", "controller"):
        w = work[name]
        assert w["on_tick_ms"] > 0 and w["inputs_ms"] > 0 and w["outputs_ms"] > 0, (name, w)
        assert math.isclose(w["total_ms"], w["inputs_ms"] + w["on_tick_ms"] + w["outputs_ms"])
    block = bench._work_block({"pipeline": {"record": {"runs": [{"work": work}],
                                                       "cpu_s_per_sim_s_all": {"median": 0.6}}},
                               "sim_alone": {"compute_only": {k: {"median": 100.0} for k in
                                                              ("sense_us", "step_us", "messages_us")}}})
    assert math.isclose(block["by_process_ms_per_tick"]["sim"], 0.3)
    assert math.isclose(block["pipeline_cpu_ms_per_tick"], 10.0)
    assert 0 < block["work_share_of_cpu"] < 1
