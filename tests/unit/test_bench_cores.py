"""The bench's per-operation costs of the cores return sane structures (no timing is asserted)."""

from __future__ import annotations

import math

import numpy as np
from zenav.processes.tools.bench import cores


def test_core_costs_are_positive_finite_numbers():
    for figures in (cores.ekf_step_us(20), cores.controller_step_us(20)):
        assert figures["p50"] > 0 and figures["p99"] >= figures["p50"]
    codec = cores.codec_us(5)
    assert codec["scan_bytes"] > 1000 and codec["clock_bytes"] < codec["odom_bytes"]
    assert all(v > 0 and math.isfinite(v) for v in codec.values())


def test_mapper_growth_has_sizes_beams_and_growth_ratios():
    g = cores.mapper_growth_ms(map_sizes_m=(10, 20), beam_counts=(30, 60), scans=2)
    assert {"per_scan_10m", "per_scan_20m", "per_scan_30beams", "per_scan_60beams", "growth_area_x4",
            "growth_beams_x2"} <= set(g)
    assert all(np.isfinite(v) and v > 0 for v in g.values())


def test_mapper_update_cost_runs_on_two_map_sizes():
    # no timing is asserted (shared machine): the measurement runs and is positive
    assert cores.mapper_update_cost(20.0, beams=45, scans=3) > 0
    assert cores.mapper_update_cost(60.0, beams=45, scans=3) > 0
