"""The real pipeline: six OS processes over a real zenoh bus on loopback, real MuJoCo, to the goal."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zenav.common.protocol.codec import decode
from zenav.common.recording.reader import read_mcap
from zenav.common.protocol.topics import TOPICS

REPO = Path(__file__).resolve().parents[2]
RUN_TIMEOUT_S = 300


def zenav(*args, timeout=RUN_TIMEOUT_S) -> subprocess.CompletedProcess:
    env = dict(os.environ, RERUN_ANALYTICS="0")
    return subprocess.run([sys.executable, "-m", "zenav.processes.supervisor", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def rerun_cli() -> str:
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert exe, "the rerun CLI ships with rerun-sdk and must be on PATH"
    return exe


@pytest.fixture(scope="module")
def default_run(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path_factory.mktemp("run") / "default"
    result = zenav("run", "--scenario", "default", "--out", str(out), "--quiet")
    return result, out


def test_default_run_reaches_the_goal_without_collision(default_run):
    result, out = default_run
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] is True
    assert summary["collisions"] == 0
    assert summary["path"]["planned_length_m"] >= 15.0
    for mode in ("ekf", "odom_only", "dead_reckoning"):
        e = summary["estimation"][mode]
        required = {"mean_pos_err_m", "rms_pos_err_m", "max_pos_err_m", "mean_heading_err_rad",
                    "rms_heading_err_rad"}
        assert required <= set(e)
        assert all(np.isfinite(e[k]) for k in required)
    for key in ("reference_dev_mean_m", "reference_dev_p95_m", "reference_dev_max_m", "tracking_dev_mean_m",
                "tracking_dev_max_m", "reference_within_0_1_pct", "reference_within_0_2_pct",
                "reference_within_0_5_pct", "length_m", "planned_length_m", "smoothness_rad", "completion_time_s"):
        assert summary["path"][key] is not None, key
    path = summary["path"]
    assert len(path["legs"]) >= 1 and path["replans"] == sum(leg["replans"] for leg in path["legs"])
    # every plan the run published has the reason its query gave (none unknown)
    assert sum(path["replan_reasons"].values()) == path["replans"] and "unknown" not in path["replan_reasons"]
    for leg in path["legs"]:  # a leg never replanned has one plan: both deviations are from it
        if leg["replans"] == 0:
            assert leg["reference_dev_max_m"] == leg["tracking_dev_max_m"]
    assert summary["realtime_factor"] > 0
    assert "reached goal: True" in result.stdout


def test_every_mcap_message_decodes_as_the_type_its_schema_names(default_run):
    _, out = default_run
    mcaps = sorted(out.glob("*.mcap"))
    assert {p.stem for p in mcaps} == {"sim", "estimator", "mapper", "planner", "controller", "supervisor"}
    seen_topics = set()
    for path in mcaps:
        n = 0
        for topic, msgtype, _, raw in read_mcap(path):
            name = topic.split("/", 2)[2]
            assert TOPICS[name].msgtype == msgtype
            decode(raw, msgtype)
            seen_topics.add(name)
            n += 1
        assert n > 0, path
    assert {"clock", "odom", "imu", "scan", "ground_truth/odom", "estimate/ekf", "map", "costmap",
            "plan", "cmd_vel", "goal_pose", "events"} <= seen_topics


def test_recordings_pass_the_rerun_checks(default_run):
    _, out = default_run
    rerun = rerun_cli()
    for path in sorted(out.glob("*.mcap")):
        check = subprocess.run([rerun, "mcap", "check", str(path)], capture_output=True, text=True)
        assert check.returncode == 0, check.stdout + check.stderr
        conv = subprocess.run([rerun, "mcap", "convert", str(path), "--disable-raw-fallback", "-o",
                               str(out / f"{path.stem}.converted.rrd.tmp")], capture_output=True, text=True)
        assert conv.returncode == 0, conv.stdout + conv.stderr
    rrds = sorted(out.glob("*.rrd"))
    assert len(rrds) == 6
    verify = subprocess.run([rerun, "rrd", "verify", *map(str, rrds)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    assert "6 files verified without error" in verify.stdout + verify.stderr


def test_trajectories_have_one_line_per_tick(default_run):
    _, out = default_run
    gt = np.loadtxt(out / "trajectories" / "ground_truth.tum", ndmin=2)
    assert gt.shape[1] == 8
    assert np.allclose(np.diff(gt[:, 0]), 1 / 60, atol=1e-6)
    for mode in ("ekf", "odom_only", "dead_reckoning"):
        est = np.loadtxt(out / "trajectories" / f"{mode}.tum", ndmin=2)
        assert abs(len(est) - len(gt)) <= 1
        assert np.allclose(np.linalg.norm(est[:, 4:8], axis=1), 1.0)


def test_unknown_scenario_exits_2_with_one_line():
    result = zenav("run", "--scenario", "no_such_place", timeout=60)
    assert result.returncode == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "unknown scenario 'no_such_place'" in lines[0]


def test_bad_flag_exits_non_zero_with_a_reason():
    result = zenav("run", "--no-such-flag", timeout=60)
    assert result.returncode == 2
    assert "unrecognized arguments: --no-such-flag" in result.stderr


def test_unknown_command_exits_2():
    result = zenav("fly", timeout=60)
    assert result.returncode == 2
    assert "unknown command 'fly'" in result.stderr
