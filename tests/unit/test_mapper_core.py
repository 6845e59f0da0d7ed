"""processes/mapper/core.py: the 3D layer's height band."""

import pytest

from zenav.common.scenario.load import load
from zenav.processes.mapper.core import height_band


def test_the_height_band_runs_from_the_floor_clearance_to_the_robot_top_when_a_3d_lidar_is_fitted():
    assert height_band(load("default")) is None
    sc = load("forks_3d")
    lo, hi = height_band(sc)
    assert lo == sc.mapper.floor_clearance_m
    assert hi == pytest.approx(sc.robot.height_m + sc.mapper.top_margin_m)

