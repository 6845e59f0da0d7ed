"""The bench's statistics: order statistics, spreads over repeats."""

from __future__ import annotations

import pytest
from zenav.processes.tools.bench.stats import dist, repeated, spread


def test_dist_gives_order_statistics_and_handles_no_samples():
    d = dist(range(1, 101))
    assert d["n"] == 100 and d["min"] == 1 and d["max"] == 100
    assert d["p50"] == pytest.approx(50.5) and 98 < d["p99"] <= 100
    assert dist([])["p50"] is None


def test_spread_and_repeated_report_min_median_max_over_repeats():
    s = spread([3.0, None, 1.0, 2.0])
    assert (s["min"], s["median"], s["max"]) == (1.0, 2.0, 3.0)
    calls = iter([{"a": 1.0}, {"a": 5.0}, {"a": 2.0}])
    r = repeated(lambda: next(calls), 3)
    assert r["a"]["median"] == 2.0 and r["a"]["values"] == [1.0, 5.0, 2.0]
