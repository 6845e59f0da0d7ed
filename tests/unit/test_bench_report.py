"""The bench's targets against the medians."""

from __future__ import annotations

import pytest
from zenav.processes.tools.bench.report import targets


def test_targets_say_by_how_much_a_target_is_missed():
    res = {"pipeline": {"record": {"steady_rtf": {"median": 4.0}, "summary_rtf": {"median": 25.0},
                                   "tick_latency_p99_ms": {"median": 10.0}},
                        "share_of_ceiling": 0.25},
           "ops": {"mapper_growth_ms": {"growth_area_x25": {"median": 1.5}}}}
    t = {x["target"].split(",")[0].split(" (")[0]: x for x in targets(res)}
    rtf = t["lockstep pipeline with recording"]
    assert not rtf["met"] and rtf["factor_short"] == pytest.approx(5.0)
    assert t["same"]["met"]
    assert t["tick latency p99"]["factor_short"] == pytest.approx(2.0)  # observer: no sim figure
    assert t["pipeline share of the sim-alone ceiling"]["factor_short"] == pytest.approx(2.0)
    assert t["mapper per-scan cost"]["met"]


def test_the_second_marks_are_judged_in_the_same_run():
    res = {"pipeline": {"record": {"steady_rtf": {"median": 4.0}, "sim_tick_latency_p99_ms": {"median": 8.5},
                                   "summed_peak_rss_mb": {"median": 950.0}, "peak_summed_pss_mb": {"median": 500.0}},
                        "share_of_ceiling": 0.32},
           "work": {"rtf_bound_work_only": 10.0}}
    t = {x["target"]: x for x in targets(res) if x["target"].startswith("second marks")}
    assert t["second marks: share of the sim-alone ceiling"]["met"]
    work = t["second marks: share of the work-only bound"]
    assert work["measured"] == pytest.approx(0.4) and work["factor_short"] == pytest.approx(1.5)
    assert not t["second marks: tick latency p99, sim-measured (ms)"]["met"]
    assert not t["second marks: memory of all processes with recording, summed peak RSS (MB)"]["met"]
    assert t["second marks: memory of all processes with recording, peak summed PSS (MB)"]["met"]


def test_the_wait_lines_name_what_each_process_waited_on_longest():
    from zenav.processes.tools.bench.report import _wait_lines

    wait = lambda ticks, total, mx: {"ticks": ticks, "total_s": total, "max_ms": mx, "p50_ms": 1.0, "p99_ms": 2.0}
    run = {"sim_tick_latency_by_phase_ms": {"0": {"p50": 3.6, "p99": 9.0}, "3": {"p50": 2.1, "p99": 7.8}},
           "waits": {"controller": {"plan": wait(3, 0.17, 154.0), "estimate/ekf": wait(2429, 7.35, 91.0),
                                    "held": wait(4, 0.0, 0.0), "scan": wait(24, 0.09, 7.7),
                                    "map_odom": wait(5, 0.02, 5.6)}}}
    lines = _wait_lines({"pipeline": {"record": {"runs": [run]}}})
    assert lines[0].endswith("0: 3.6 / 9.0, 3: 2.1 / 7.8")
    controller = lines[2]
    # the three longest in all, longest first
    assert controller.index("estimate/ekf 2429") < controller.index("plan 3") < controller.index("scan 24")
    assert "map_odom" not in controller and "held" not in controller
    assert _wait_lines({"pipeline": {"record": {"runs": []}}}) == []
