"""common/evaluation/summary.py on a hand-made run folder whose mapper and estimator were restarted:
the figures come from every instance's recording, the map's from the last instance."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from zenav.common.evaluation.mapquality import gt_window
from zenav.common.evaluation.summary import summarize
from zenav.common.grid import FREE, OCCUPIED, UNKNOWN, GridSpec
from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import encode
from zenav.common.recording.sinks import McapSink, NullRerun
from zenav.common.scenario.load import load
from zenav.common.scenario.world import ground_truth_grid

ODOM, GRID = "nav_msgs/msg/Odometry", "nav_msgs/msg/OccupancyGrid"
GT_XY = (1.0, 1.0)  # [m] the robot stands here, still, the whole run
VAR_X = 0.01  # [m^2] the estimate's published x variance


def write(path, items) -> None:
    """items: (topic name, ROS 2 type, tick, message) into an MCAP as the processes write it."""
    sink = McapSink(path)
    for name, msgtype, tick, msg in items:
        sink.write(f"/carter/{name}", msgtype, encode(msg, msgtype), tick_to_ns(tick))
    sink.close()


def odom(tick: int, x: float, var_x: float = 0.0):
    return messages.odometry(tick_to_ns(tick), x, GT_XY[1], 0.0, 0.0, 0.0,
                             pose_cov=[var_x, 1.0, 1.0, 1.0, 1.0, 1.0])


def estimates(ticks, x_err: float):
    return [("estimate/ekf", ODOM, k, odom(k, GT_XY[0] + x_err, VAR_X)) for k in ticks]


@pytest.fixture
def restarted_run(tmp_path):
    """60 ticks; the estimator restarted at tick 30, the mapper after its first map (tick 6).
    The first instances are off (estimate 0.1 m off, an unseen map); the later ones are right
    (estimate 0.2 m off: NEES 4, the map is the ground truth)."""
    sc = load("default")
    write(tmp_path / "sim.mcap", [("ground_truth/odom", ODOM, k, odom(k, GT_XY[0])) for k in range(60)])
    write(tmp_path / "estimator.mcap", estimates(range(0, 30), 0.1))
    write(tmp_path / "estimator.1.mcap", estimates(range(30, 60), 0.2))
    grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
    unseen = np.full(grid.shape, UNKNOWN, np.int8)
    truth = np.full(grid.shape, FREE, np.int8)
    rows, cols = gt_window(grid, sc)
    h2d = sc.sensors.lidar2d.mount_xyz_m[2]
    truth[rows, cols] = np.where(ground_truth_grid(sc, grid.resolution_m, (h2d, h2d)), OCCUPIED, FREE)
    for path, tick, data in ((tmp_path / "mapper.mcap", 6, unseen), (tmp_path / "mapper.1.mcap", 36, truth)):
        msg = messages.occupancy_grid(tick_to_ns(tick), grid.resolution_m, grid.origin_xy, data)
        write(path, [("map", GRID, tick, msg)])
    (tmp_path / "trajectories").mkdir()
    return tmp_path, sc


def test_the_map_figures_come_from_the_restarted_mappers_last_map(restarted_run):
    out, sc = restarted_run
    s = summarize(out, sc, "ekf", "timeout", 1.0, NullRerun())
    plane = s["map"]["lidar_plane"]
    assert s["map"]["map_updates"] == 2
    assert plane["seen_cells"] > 0 and plane["iou_seen"] == 1.0
    assert plane["false_occupied_cells"] == 0 and plane["missed_cells"] == 0


def test_the_nees_covers_every_estimator_instance(restarted_run):
    out, sc = restarted_run
    ekf = summarize(out, sc, "ekf", "timeout", 1.0, NullRerun())["estimation"]["ekf"]
    # NEES (0.1^2 / 0.01 = 1 for the first 30 ticks, 0.2^2 / 0.01 = 4 for the last 30)
    assert ekf["nees_samples"] == 60
    assert ekf["nees_mean"] == pytest.approx(2.5)
    assert ekf["max_pos_err_m"] == pytest.approx(0.2)
    assert not (out / "summary.json").exists()  # the supervisor writes it, once, when it is complete


@pytest.mark.parametrize("module", ["summary", "series", "mapquality", "navigation", "nees", "metrics"])
def test_an_evaluation_module_loads_no_bus_or_viewer(module):
    """Scoring a run needs arrays and the recording reader; zenoh and Rerun stay out (mcap is read
    lazily, by the reader, when a run is)."""
    code = (f"import sys, zenav.common.evaluation.{module}\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('zenoh', 'rerun', 'mcap')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", f"{module} imported {r.stdout.strip()}"
