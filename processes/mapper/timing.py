"""Timing hooks of the mapper for `zenav bench`: the wall time of one scan update and of one map
message, on synthetic scenes of a given map size."""

from __future__ import annotations

import math
import time

import numpy as np

from zenav.common.grid import GridSpec
from zenav.common.protocol import messages
from zenav.common.protocol.codec import encode
from zenav.common.scenario.params import Lidar2D, MapperParams, RobotParams
from zenav.processes.mapper.core import MapperCore


def mapper_update_cost(map_size_m: float, beams: int = 271, scans: int = 60, seed: int = 0) -> float:
    """Median wall time [ms] of one 2D scan update (trace, log-odds, map and costmap in place) on a
    map_size_m x map_size_m map at the default resolution: a robot drives a loop among random boxes
    near the map's centre, so the scans are the same whatever the map's size."""
    params, lidar = MapperParams(), Lidar2D(beams=beams)
    grid = GridSpec.covering((map_size_m, map_size_m), params.resolution_m)
    core = MapperCore(params, grid, RobotParams().inscribed_radius_m)
    rng = np.random.default_rng(seed)
    cx = cy = map_size_m / 2
    boxes = rng.uniform(-8, 8, (30, 2)) + (cx, cy)
    angles = np.linspace(-math.radians(lidar.fov_deg) / 2, math.radians(lidar.fov_deg) / 2, beams)
    times = []
    for k in range(scans):
        a = 2 * math.pi * k / scans
        pose = (cx + 3 * math.cos(a), cy + 3 * math.sin(a), a + math.pi / 2)
        world_angles = pose[2] + angles
        # ranges to the nearest box (a disc of 0.4 m) along each beam, else no return
        rel = boxes - pose[:2]
        along = rel @ np.vstack((np.cos(world_angles), np.sin(world_angles)))  # (boxes, beams)
        perp2 = (rel ** 2).sum(1)[:, None] - along ** 2
        r = np.where((along > 0) & (perp2 < 0.16), along - np.sqrt(np.maximum(0.16 - perp2, 0)), np.inf)
        ranges = r.min(axis=0) + rng.normal(0, 0.01, beams)
        ranges[ranges > lidar.range_max_m] = np.inf
        t0 = time.perf_counter()
        core.update(pose, angles, ranges, lidar.range_max_m)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def map_publish_cost(map_size_m: float, resolution_m: float = MapperParams.resolution_m) -> float:
    """Wall time [ms] to build and CDR-encode one map message of map_size_m x map_size_m (the part of
    a scan tick that does grow with the map's area)."""
    grid = GridSpec.covering((map_size_m, map_size_m), resolution_m)
    occ = np.zeros(grid.shape, np.int8)
    t0 = time.perf_counter()
    encode(messages.occupancy_grid(0, resolution_m, grid.origin_xy, occ), "nav_msgs/msg/OccupancyGrid")
    return (time.perf_counter() - t0) * 1e3
