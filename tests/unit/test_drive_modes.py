"""--drive-with: the study's blind modes (an estimate alone) beside "+map" (the estimate moved by the
mapper's map_odom), from the flag through the drive pose to the summary's drive row and compare."""

from __future__ import annotations

import math

import pytest
from zenav.common.drive_pose import DriveInputs
from zenav.common.geometry import compose
from zenav.common.protocol import messages
from zenav.common.protocol.clock import tick_to_ns
from zenav.common.protocol.codec import encode
from zenav.common.protocol.topics import DRIVE_MODES, ESTIMATE_MODES, PIPELINE_LAG
from zenav.common.recording.sinks import McapSink, NullRerun
from zenav.common.runtime.flags import process_parser
from zenav.common.scenario.load import load
from zenav.processes.supervisor.shell import run_parser
from zenav.processes.tools import compare
from zenav.processes.tools.compare_report import ended_cells

ODOM, TF = "nav_msgs/msg/Odometry", "geometry_msgs/msg/TransformStamped"
ESTIMATE = (3.0, 1.0, 0.4)  # (x [m], y [m], yaw [rad]) in the estimator's odom frame
MAP_ODOM = (0.5, -0.2, math.pi / 2)  # map <- odom, as the mapper publishes it


def tick_inputs(mode_estimate: str) -> dict:
    """One tick's inputs: every estimate at ESTIMATE, map_odom, the first goal."""
    sc = load("default")
    inputs = {f"estimate/{m}": messages.odometry(0, *ESTIMATE, 0.5, 0.0) for m in ESTIMATE_MODES}
    inputs["map_odom"] = messages.transform_stamped(0, *MAP_ODOM)
    inputs["goal_pose"] = messages.pose_stamped(0, *sc.goal_poses[0])
    return inputs


@pytest.mark.parametrize("mode", ESTIMATE_MODES)
def test_a_blind_mode_drives_by_its_estimate_even_with_a_map_correction_at_hand(mode):
    drive = DriveInputs(load("default"), mode)
    assert drive.estimate == f"estimate/{mode}"
    pose, goal = drive.update(0, tick_inputs(mode))
    assert pose == pytest.approx(ESTIMATE, abs=1e-12)
    assert goal == tuple(load("default").goal_poses[0])


@pytest.mark.parametrize("mode", ESTIMATE_MODES)
def test_a_map_mode_drives_by_its_estimate_moved_by_map_odom(mode):
    drive = DriveInputs(load("default"), mode + "+map")
    assert drive.estimate == f"estimate/{mode}"
    inputs = tick_inputs(mode)
    pose, _ = drive.update(0, inputs)
    assert pose == pytest.approx(compose(MAP_ODOM, ESTIMATE), abs=1e-12)
    assert pose[:2] != pytest.approx(ESTIMATE[:2], abs=0.1)  # the correction is not small here
    del inputs["map_odom"]  # a tick without one keeps the last
    assert drive.update(1, inputs)[0] == pytest.approx(pose, abs=1e-12)


def test_the_flag_takes_every_drive_mode_and_defaults_to_ekf_with_the_map():
    assert process_parser("planner", "doc").parse_args([]).drive_with == "ekf+map"
    assert run_parser().parse_args([]).drive_with == "ekf+map"
    for mode in DRIVE_MODES:
        assert run_parser().parse_args(["--drive-with", mode]).drive_with == mode
    with pytest.raises(SystemExit) as exc:
        run_parser().parse_args(["--drive-with", "gps"])
    assert exc.value.code == 2


def test_compare_drives_the_three_estimates_blind_and_ekf_with_the_map():
    assert compare.parser().parse_args([]).modes == "ekf,odom_only,dead_reckoning,ekf+map"
    assert compare.main(["--modes", "ekf,gps"]) == 2


# ---- the summary's drive row ---------------------------------------------------------------------
GT = (1.0, 1.0, 0.0)  # the robot stands here, still
OFF_M = 0.1  # [m] the EKF's x error; map_odom (from tick 0) takes it away
TICKS = 60


def write(path, items) -> None:
    sink = McapSink(path)
    for name, msgtype, tick, msg in items:
        sink.write(f"/carter/{name}", msgtype, encode(msg, msgtype), tick_to_ns(tick))
    sink.close()


@pytest.fixture
def still_run(tmp_path):
    cov = [0.01, 0.01, 1.0, 1.0, 1.0, 0.01]
    write(tmp_path / "sim.mcap", [("ground_truth/odom", ODOM, k, messages.odometry(tick_to_ns(k), *GT, 0.0, 0.0))
                                  for k in range(TICKS)])
    write(tmp_path / "estimator.mcap", [(f"estimate/{m}", ODOM, k, messages.odometry(
        tick_to_ns(k), GT[0] + OFF_M, GT[1], GT[2], 0.0, 0.0, pose_cov=cov)) for k in range(TICKS) for m in ESTIMATE_MODES])
    write(tmp_path / "mapper.mcap", [("map_odom", TF, 0, messages.transform_stamped(0, -OFF_M, 0.0, 0.0))])
    (tmp_path / "trajectories").mkdir()
    return tmp_path


@pytest.mark.parametrize("mode", ESTIMATE_MODES)
def test_the_summary_drive_row_is_the_pose_driven_by(still_run, mode):
    from zenav.common.evaluation.summary import summarize

    sc = load("default")
    blind = summarize(still_run, sc, mode, "timeout", 1.0, NullRerun())
    loc = blind["localization"]
    assert loc["drive_with"] == mode and loc["map_corrected"] is False
    assert loc["mean_pos_err_m"] == pytest.approx(OFF_M) and loc["max_pos_err_m"] == pytest.approx(OFF_M)
    corrected = summarize(still_run, sc, mode + "+map", "timeout", 1.0, NullRerun())["localization"]
    assert corrected["map_corrected"] is True
    # the correction of tick 0 is held from tick PIPELINE_LAG on; before it the estimate is driven by
    assert corrected["max_pos_err_m"] == pytest.approx(OFF_M)
    assert corrected["mean_pos_err_m"] == pytest.approx(OFF_M * PIPELINE_LAG / TICKS)
    # where the run ended: ground truth at its last tick
    assert blind["end_xy_m"] == pytest.approx(GT[:2])
    goal = sc.goal_poses[-1]
    assert blind["end_to_goal_m"] == pytest.approx(math.hypot(goal[0] - GT[0], goal[1] - GT[1]))


# ---- compare: the estimator a mode drove by, and how a run ended ----------------------------------
def summary(**kw) -> dict:
    s = {"drive_with": "ekf+map", "collisions": 0, "reached_goal": False, "outcome": "timeout",
         "estimation": {"ekf": {"rms_pos_err_m": 0.02, "nees_mean": 3.0, "nees_inside": True, "nees_band": [1, 5]},
                        "odom_only": {"rms_pos_err_m": 0.5}},
         "path": {}, "localization": {"rms_pos_err_m": 0.01}, "end_xy_m": [4.0, 5.0], "end_to_goal_m": 2.5}
    return s | kw


def test_a_map_mode_is_scored_by_its_estimator_and_a_run_by_how_it_ended():
    t1, t2 = compare.run_figures({"summary": summary(), "modes": {}})
    assert t1["rms_pos_err_m"] == 0.02 and t1["nees_mean"] == 3.0 and t1["nees_inside"] is True
    assert t2["outcome"] == "timeout" and t2["end_xy_m"] == [4.0, 5.0] and t2["end_to_goal_m"] == 2.5
    t1, _ = compare.run_figures({"summary": summary(drive_with="odom_only"), "modes": {}})
    assert t1["rms_pos_err_m"] == 0.5 and t1["nees_mean"] is None
    assert compare.run_outcome(summary(collisions=1, outcome="collision")) == "collision"
    assert compare.run_outcome(summary(reached_goal=True, outcome="arrived")) == "reached goal"
    assert compare.run_outcome(summary(outcome="arrived")) == "stopped off goal"
    assert compare.run_outcome(summary(outcome="planner crashed repeatedly")) == "planner crashed repeatedly"


def test_the_ended_cells_list_each_seed_and_the_mean_distance_to_the_goal():
    row = {"outcome": ["reached goal", "collision"], "end_xy_m": [[1.0, 2.0], [3.456, 4.0]],
           "end_to_goal_m": compare.stats([0.1, 0.3])}
    assert ended_cells(row) == ["reached goal; collision", "1.00, 2.00; 3.46, 4.00", "0.200 ± 0.100"]
