"""Faults injected into real runs: a killed process is restarted and rejoins, a killed supervisor
leaves nothing running and a readable recording, bad configuration exits 2 with one line."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from zenav.common.recording.reader import read_mcap
from zenav.common.recording.recovery import mcap_is_complete
from tests.integration.runs import pids_of, sigkill_the, wait_for_line

REPO = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, RERUN_ANALYTICS="0")


def start_run(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "zenav.processes.supervisor", "run", "--out", str(out),
                             "--quiet", *extra], cwd=REPO, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_a_killed_estimator_is_restarted_and_the_run_reaches_the_goal(tmp_path):
    out = tmp_path / "kill_estimator"
    proc = start_run(out)
    assert wait_for_line(out / "sim.log", "all processes ready", 120), "the run did not start"
    time.sleep(4.0)  # well into the drive
    sigkill_the("estimator", out)
    stdout, stderr = proc.communicate(timeout=400)
    assert "estimator vanished" in stderr and "restart 1/3" in stderr, stderr
    assert proc.returncode == 0, stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0
    # it resumed in its old frame (from its checkpoint), so the map correction still fits the estimate
    assert "resumed every estimate from the checkpoint" in (out / "estimator.log").read_text()
    assert (out / "estimator.1.mcap").exists()
    # the killed instance's recording was recovered and every MCAP is whole and decodable
    assert "estimator.mcap" in summary["recovered_recordings"]
    for path in out.glob("*.mcap"):
        assert mcap_is_complete(path), path
        assert sum(1 for _ in read_mcap(path)) > 0, path
    est = np.loadtxt(out / "trajectories" / "ekf.tum", ndmin=2)
    assert np.all(np.isfinite(est))


TWO_GOALS = """
name = "two_goals"
description = "a corridor with a pallet in it, two goals in a row"
seed = 4
time_limit_s = 90.0
start = [1.2, 2.0, 0.0]

[[goals]]
pose = [5.0, 2.0, 0.0]

[[goals]]
pose = [9.5, 2.0, 0.0]

[world]
size_m = [11.0, 4.0]

[[world.pallets]]
center = [7.2, 3.4]
size = [1.2, 1.0]
height_m = 1.0
"""


def test_a_controller_killed_after_the_first_goal_resumes_at_the_second(tmp_path):
    scenario = tmp_path / "two_goals.toml"
    scenario.write_text(TWO_GOALS)
    out = tmp_path / "kill_controller"
    proc = start_run(out, "--scenario", str(scenario))
    assert wait_for_line(out / "controller.log", "on to goal 2 of 2", 180), "the first goal was not passed"
    time.sleep(1.0)  # on past the first goal's waypoint radius: a restart at goal 1 would turn back
    sigkill_the("controller", out)
    stdout, stderr = proc.communicate(timeout=400)
    assert "restart 1/3" in stderr and "goal_pose re-sent: goal 2 of 2" in stderr, stderr
    assert proc.returncode == 0, stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0 and summary["goals_visited"] == 2
    # the restarted controller drove on to the second goal, not back to the first
    gt = np.loadtxt(out / "trajectories" / "ground_truth.tum", ndmin=2)
    after = gt[gt[:, 1] > 5.5]
    assert len(after) and np.all(np.diff(gt[np.argmax(gt[:, 1] > 5.5):, 1]) > -0.02)
    waypoints = [e for e in summary["events"] if e["kind"] == "waypoint"]
    # the first instance announced goal 2, and the restarted one resumed there (and says so)
    assert waypoints and all(e["index"] == 1 for e in waypoints)


def test_a_killed_supervisor_leaves_nothing_running_and_says_interrupted(tmp_path):
    out = tmp_path / "kill_supervisor"
    proc = start_run(out)
    assert wait_for_line(out / "sim.log", "all processes ready", 120), "the run did not start"
    time.sleep(2.0)
    children = [p for p in pids_of(f"processes\\.(sim|estimator|mapper|planner|controller) .*{out}")]
    assert len(children) == 5
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() for p in children):
        time.sleep(0.2)
    assert not [p for p in children if Path(f"/proc/{p}").exists()], "children outlived the supervisor"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["outcome"] == "running"
    # the children were told (SIGINT on their parent's death) and finished their recordings
    for name in ("sim", "estimator", "mapper", "planner", "controller"):
        assert mcap_is_complete(out / f"{name}.mcap"), name


def _run_exit(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "zenav.processes.supervisor", *args], cwd=REPO, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def _one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    return lines[0]


def test_a_port_in_use_exits_2_with_one_line(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        result = _run_exit("run", "--out", str(tmp_path / "r"), "--listen", f"tcp/127.0.0.1:{port}")
    assert result.returncode == 2
    assert "cannot open zenoh session" in _one_line(result.stderr)


def test_an_unwritable_output_folder_exits_2_with_one_line():
    result = _run_exit("run", "--out", "/proc/zenav-cannot-write-here")
    assert result.returncode == 2
    assert "zenav run:" in _one_line(result.stderr)


def test_an_unreachable_endpoint_exits_2_with_one_line():
    result = _run_exit("process", "estimator", "--connect", "tcp/127.0.0.1:1")
    assert result.returncode == 2
    assert "no zenoh peer answered at tcp/127.0.0.1:1" in _one_line(result.stderr)
    assert not pids_of("zenav.processes.estimator --connect tcp/127.0.0.1:1")


def test_a_process_that_keeps_crashing_ends_the_run_with_a_clear_reason(tmp_path):
    out = tmp_path / "crash_loop"
    proc = start_run(out)
    assert wait_for_line(out / "sim.log", "all processes ready", 120), "the run did not start"
    killed: set[int] = set()
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        for pid in pids_of(f"zenav.processes.planner .*{out}"):
            if pid not in killed:
                killed.add(pid)
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.1)
    stdout, stderr = proc.communicate(timeout=120)
    assert len(killed) == 4  # the first instance and its three restarts
    assert proc.returncode == 1
    assert "planner crashed 4 times" in stderr and "giving up" in stderr, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "planner crashed repeatedly" and summary["interrupted"] is True
    assert summary["reached_goal"] is False
