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
