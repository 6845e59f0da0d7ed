"""processes/mapper/core.py: the LiDAR's pose from the base's and the 3D layer's height band."""

import math

import pytest

from zenav.common.scenario.load import load
from zenav.processes.mapper.core import height_band, lidar_pose


def test_lidar_pose_composes_the_mount_offset_in_the_base_frame():
    x, y, yaw = lidar_pose((1.0, 2.0, math.pi / 2), (0.3, 0.1, 0.2))
    assert (x, y, yaw) == pytest.approx((0.9, 2.3, math.pi / 2), abs=1e-12)


def test_the_height_band_runs_from_the_floor_clearance_to_the_robot_top_when_a_3d_lidar_is_fitted():
    assert height_band(load("default")) is None
    sc = load("forks_3d")
    lo, hi = height_band(sc)
    assert lo == sc.mapper.floor_clearance_m
    assert hi == pytest.approx(sc.robot.height_m + sc.mapper.top_margin_m)

