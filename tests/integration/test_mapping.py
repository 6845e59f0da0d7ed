"""The mapper in the real pipeline: the map against ground truth, the costmap against one inflation of
the final map, and the raised forks seen by the 3D LiDAR before the robot is near them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zenav.common.protocol import messages
from zenav.common.protocol.codec import decode
from zenav.common.grid import OCCUPIED, UNKNOWN, GridSpec
from zenav.common.scenario.load import load
from zenav.common.recording.reader import read_mcap
from zenav.processes.mapper.costmap import inflate

REPO = Path(__file__).resolve().parents[2]


def run(scenario: str, out: Path, *flags: str) -> dict:
    env = dict(os.environ, RERUN_ANALYTICS="0")
    result = subprocess.run([sys.executable, "-m", "zenav.processes.supervisor", "run", "--scenario", scenario,
                             "--out", str(out), "--quiet", *flags], cwd=REPO, env=env, capture_output=True,
                            text=True, timeout=300)
    assert (out / "summary.json").exists(), result.stdout + result.stderr
    return json.loads((out / "summary.json").read_text())


def last_grid(mcap: Path, topic: str):
    grid = cells = None
    for _, msgtype, _, raw in read_mcap(mcap, [f"/carter/{topic}"]):
        msg = decode(raw, msgtype)
        grid, cells = GridSpec.of_message(msg), messages.grid_array(msg).copy()
    return grid, cells


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mapping") / "default"
    return run("default", out), out


@pytest.fixture(scope="module")
def forks_3d_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mapping") / "forks_3d"
    return run("forks_3d", out), out


# The map's IoU over the seen cells, on every seed: the 0.88, set before the sweeps of
# docs/physics.md were run with the map's clearing margin (seeds 1-10 of the one-layer mapper
# measured 0.755-0.916).
MIN_DEFAULT_IOU = 0.88


def test_default_map_matches_ground_truth_over_the_seen_cells(default_run):
    summary, _ = default_run
    fig = summary["map"]["lidar_plane"]
    assert fig["iou_seen"] >= MIN_DEFAULT_IOU, fig
    assert fig["seen_share"] > 0.5
    assert fig["false_occupied_cells"] < 0.05 * fig["occupied_cells"]
    assert summary["map"]["map_updates"] > 200


# The bars the localisation is held to on every seed (set before these runs were measured): the
# pose driven by within 2 cm RMS and nearly every scan matched and inserted; the map held to the
# default bar above. Each drive mode by its own estimate, corrected by scan matching.
MAX_DRIVE_RMS_M = 0.02
MIN_IOU = MIN_DEFAULT_IOU
MIN_INSERTED_SHARE = 0.9


# odom_only+map seed 8 locked the map a cell off while the correction took half of each match's
# heading (0.060 m RMS, IoU 0.489): odometry's heading drift through the first aisle went into the map
@pytest.mark.parametrize("seed,mode", [(2, "odom_only+map"), (3, "dead_reckoning+map"), (13, "ekf+map"),
                                       (8, "odom_only+map")])
def test_every_drive_mode_localises_and_maps_on_several_seeds(tmp_path, seed, mode):
    summary = run("default", tmp_path / "run", "--seed", str(seed), "--drive-with", mode)
    loc, fig = summary["localization"], summary["map"]["lidar_plane"]
    assert summary["reached_goal"] and summary["collisions"] == 0, summary["outcome"]
    assert loc["rms_pos_err_m"] <= MAX_DRIVE_RMS_M, loc
    assert fig["iou_seen"] >= MIN_IOU, fig
    assert loc["scans_inserted_share"] >= MIN_INSERTED_SHARE, loc
    assert loc["scans_rejected_share"] + loc["scans_unmatched_share"] <= 1 - MIN_INSERTED_SHARE, loc
    stats = summary["process_stats"]["mapper"]["scan_matching"]
    assert stats["inserted"] + stats["untrusted"] == stats["scans"]


def test_default_costmap_is_one_inflation_of_the_final_map(default_run):
    summary, out = default_run
    sc = load("default")
    grid, occ = last_grid(out / "mapper.mcap", "map")
    grid_c, cost = last_grid(out / "mapper.mcap", "costmap")
    assert grid == grid_c
    p = sc.mapper
    # the mapper's own resolution: the message carries it as float32 (0.050000001), which moves
    # distances by enough to change a few cells' floor(cost)
    assert grid.resolution_m == pytest.approx(p.resolution_m)
    expected = inflate(occ == OCCUPIED, p.resolution_m, sc.robot.inscribed_radius_m, p.inflation_radius_m,
                       p.cost_scaling)
    expected[(occ == UNKNOWN) & (expected == 0)] = UNKNOWN
    assert np.array_equal(cost, expected)
    assert summary["process_stats"]["mapper"]["dropped"] == {}


def test_forks_3d_every_fork_cell_is_marked_before_the_robot_is_within_1_m(forks_3d_run):
    summary, _ = forks_3d_run
    forks = summary["map"]["forks"]
    assert forks["fork_cells"] > 20
    assert forks["all_marked_before_near"], forks
    assert summary["collisions"] == 0
    assert summary["map"]["up_to_robot_top"]["iou_seen"] > 0.8
