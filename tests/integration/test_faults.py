"""Processes killed in real runs: one downstream of the sim is restarted and rejoins, also after
the first of several goals; one that keeps crashing ends the run; the sim's death ends it cleanly;
a killed supervisor leaves nothing running. Each checks the killed process's recordings mended."""

from __future__ import annotations

import json
import os
import re
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from zenav.common.protocol import messages
from zenav.common.protocol.codec import decode
from zenav.common.protocol.topics import TOPICS, published_by
from zenav.common.recording.reader import read_mcap
from zenav.common.recording.recovery import mcap_is_complete, recover_mcap, recover_rrd
from zenav.common.runtime.bus import Bus
from zenav.common.runtime.spawn import free_port
from tests.integration.runs import no_run_left_behind  # noqa: F401 - a fixture, autouse
from tests.integration.runs import (DOWNSTREAM, AliveWatch, SimClock, assert_recordings_whole,
                                    messages_on_disk, pids_of, rrd_verifies, sigkill_the, start_run,
                                    wait_for_line, wait_for_new_pid)

SEEN_WITHIN_S = 0.5  # [s] wall: a SIGKILLed process's liveliness token is gone ("seen in ms")
FIRST_BACKOFF_S = 0.5  # [s] the restart policy's first back-off (restart.py RESTART_BACKOFF_S)
RESPAWN_SLACK_S = 1.0  # [s] wall beyond the back-off for the supervisor's loop and process start


def assert_mended(out: Path, name: str, summary: dict) -> None:
    """The killed instance's MCAP rewritten from what reached the disk (the original kept as
    `<name>.partial`, every message of it kept) and its .rrd given a footer (`<name>.partial.rrd`)."""
    assert f"{name}.mcap" in summary["recovered_recordings"], summary["recovered_recordings"]
    partial = out / f"{name}.partial"
    assert partial.exists() and not mcap_is_complete(partial)
    kept = sum(1 for _ in read_mcap(out / f"{name}.mcap"))
    assert kept == messages_on_disk(partial) > 0
    if f"{name}.rrd" in summary["recovered_recordings"]:
        assert (out / f"{name}.partial.rrd").exists()
    assert rrd_verifies(out / f"{name}.rrd")


KILL_EVERY_SIM_S = 7.0  # [s] of sim time between the kills, from the first at 5 s: all while driving


@dataclass
class Kill:
    killed_at: float  # [s] monotonic
    respawned_at: float | None
    gone_at: float | None  # when the bystander saw its liveliness token go


@dataclass
class KilledInTurn:
    out: Path
    stdout: str
    stderr: str
    returncode: int
    kills: dict[str, Kill]


@pytest.fixture(scope="module")
def killed_in_turn(tmp_path_factory) -> KilledInTurn:
    """One `default` run in which each downstream process is SIGKILLed in turn while the robot
    drives (at 5, 12, 19, 26 s of sim time, each once the one before has rejoined): the four rows
    of the fault table from one run instead of four."""
    out = tmp_path_factory.mktemp("faults") / "kill_in_turn"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_run(out, "--listen", endpoint)
    kills: dict[str, Kill] = {}
    try:
        assert wait_for_line(out / "sim.log", "all processes ready", 120), "the run did not start"
        with Bus.open(connect=[endpoint]) as bus:
            alive, clock = AliveWatch(bus), SimClock(bus)
            for i, name in enumerate(DOWNSTREAM):
                assert clock.wait_for(5.0 + i * KILL_EVERY_SIM_S, 120, proc), f"no sim time to kill {name}"
                pattern = f"zenav.processes.{name} .*{out}"
                old = set(pids_of(pattern))
                sigkill_the(name, out)
                killed_at = time.monotonic()
                new_pid = wait_for_new_pid(pattern, old, 10.0)
                respawned_at = time.monotonic() if new_pid is not None else None
                assert wait_for_line(out / f"{name}.log", "joining the run at tick", 60), name
                kills[name] = Kill(killed_at, respawned_at, alive.gone_at(name, killed_at - 0.1))
        stdout, stderr = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return KilledInTurn(out, stdout, stderr, proc.returncode, kills)


@pytest.mark.parametrize("name", DOWNSTREAM)
def test_a_killed_downstream_process_is_seen_restarted_and_rejoins_and_the_run_arrives(killed_in_turn, name):
    run, kill = killed_in_turn, killed_in_turn.kills[name]
    out, stdout, stderr = run.out, run.stdout, run.stderr
    assert kill.gone_at is not None and kill.gone_at - kill.killed_at < SEEN_WITHIN_S, kill
    assert kill.respawned_at is not None, "no restart"
    assert FIRST_BACKOFF_S <= kill.respawned_at - kill.killed_at < FIRST_BACKOFF_S + RESPAWN_SLACK_S
    assert f"{name} vanished" in stderr, stderr
    assert f"{name} exited (code -9); restart 1/3 in {FIRST_BACKOFF_S:.1f} s" in stderr, stderr
    assert re.search(rf"(\w+, )*{name}(, \w+)* rejoined; goal re-sent", stderr), stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "arrived" and summary["collisions"] == 0, stdout + stderr
    # the restarted instance rejoined at the current tick: it published what the process owns from
    # where the killed one stopped on, not from the start
    own = tuple(f"/{t.name}" for t in published_by(name))
    stamps = {stem: [log_ns for topic, _, log_ns, _ in read_mcap(out / f"{stem}.mcap") if topic.endswith(own)]
              for stem in (name, f"{name}.1")}
    assert stamps[name] and stamps[f"{name}.1"], {k: len(v) for k, v in stamps.items()}
    assert min(stamps[f"{name}.1"]) >= max(stamps[name]) - 1e9  # within a second of sim time
    if name == "estimator":  # in its old frame, so the map correction still fits the estimate
        assert "resumed every estimate from the checkpoint" in (out / "estimator.log").read_text()
        assert np.all(np.isfinite(np.loadtxt(out / "trajectories" / "ekf.tum", ndmin=2)))
    if name == "planner":  # the restarted planner planned afresh: the planner replans
        queries = json.loads((out / "planner.1.stats.json").read_text())["queries"]
        assert queries and queries[0]["reason"] == "no plan" and queries[0]["status"] == "replanned"
    assert_mended(out, name, summary)
    assert_recordings_whole(out)
    if name == "mapper":  # its map and map_odom, so the drive pose stays where it was
        assert "resumed the map and map_odom from the checkpoint" in (out / "mapper.log").read_text()
    assert summary["reached_goal"] and run.returncode == 0, stdout + stderr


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


@pytest.mark.parametrize("name", ["planner", "controller"])
def test_a_process_killed_after_the_first_goal_resumes_at_the_second(tmp_path, name):
    scenario = tmp_path / "two_goals.toml"
    scenario.write_text(TWO_GOALS)
    out = tmp_path / f"kill_{name}"
    proc = start_run(out, "--scenario", str(scenario))
    assert wait_for_line(out / "controller.log", "on to goal 2 of 2", 180), "the first goal was not passed"
    time.sleep(1.0)  # on past the first goal's waypoint radius: a restart at goal 1 would turn back
    sigkill_the(name, out)
    stdout, stderr = proc.communicate(timeout=400)
    assert "restart 1/3" in stderr and "goal_pose re-sent: goal 2 of 2" in stderr, stderr
    assert proc.returncode == 0, stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0 and summary["goals_visited"] == 2
    # the robot drove on to the second goal, never back towards the first
    gt = np.loadtxt(out / "trajectories" / "ground_truth.tum", ndmin=2)
    assert np.any(gt[:, 1] > 5.5) and np.all(np.diff(gt[np.argmax(gt[:, 1] > 5.5):, 1]) > -0.02)
    waypoints = [e for e in summary["events"] if e["kind"] == "waypoint"]
    # the first controller announced goal 2; a restarted one resumed there
    assert waypoints and all(e["index"] == 1 for e in waypoints)
    if name == "planner":  # every plan of the restarted planner ends at the second goal
        ends = [messages.path_xyyaw(decode(raw, TOPICS["plan"].msgtype))[-1, :2]
                for topic, _, _, raw in read_mcap(out / "planner.1.mcap") if topic.endswith("/plan")
                and len(messages.path_xyyaw(decode(raw, TOPICS["plan"].msgtype)))]
        assert ends and np.allclose(ends, [9.5, 2.0], atol=0.3), ends[:3]
    assert_mended(out, name, summary)


def test_a_process_that_keeps_crashing_ends_the_run_with_a_clear_reason(tmp_path):
    out = tmp_path / "crash_loop"
    proc = start_run(out)
    try:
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
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert len(killed) == 4  # the first instance and its three restarts
    assert proc.returncode == 1
    assert "planner crashed 4 times" in stderr and "giving up" in stderr, stderr
    for delay in ("0.5", "1.0", "2.0"):  # the back-off doubles
        assert f"in {delay} s" in stderr, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "planner crashed repeatedly" and summary["interrupted"] is True
    assert summary["reached_goal"] is False


def test_the_sim_dying_ends_the_run_with_sim_crashed_and_whole_recordings(tmp_path):
    out = tmp_path / "kill_sim"
    proc = start_run(out)
    assert wait_for_line(out / "sim.log", "all processes ready", 120), "the run did not start"
    time.sleep(3.0)
    sigkill_the("sim", out)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stdout + stderr
    assert "sim exited (code -9): the run cannot go on without it" in stderr, stderr
    assert "restart" not in stderr and "killed" not in stderr, stderr  # the others stopped on SIGINT
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "sim crashed" and summary["reached_goal"] is False
    assert summary["sim_time_s"] > 1.0  # what the sim recorded before it died was read back
    assert not pids_of(f"zenav.processes.* .*{out}"), "processes outlived the run"
    assert_mended(out, "sim", summary)
    assert_recordings_whole(out)


def test_a_killed_supervisor_leaves_nothing_running_and_says_interrupted(tmp_path):
    out = tmp_path / "kill_supervisor"
    proc = start_run(out)
    assert wait_for_line(out / "sim.log", "all processes ready", 120), "the run did not start"
    time.sleep(2.0)
    children = pids_of(f"processes\\.(sim|estimator|mapper|planner|controller) .*{out}")
    assert len(children) == 5
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() for p in children):
        time.sleep(0.2)
    assert not [p for p in children if Path(f"/proc/{p}").exists()], "children outlived the supervisor"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["outcome"] == "running"
    # the children were told (SIGINT on their parent's death) and finished their MCAP and .rrd
    own = ("supervisor.mcap", "supervisor.rrd")
    assert_recordings_whole(out, skip=own)
    for name in ("sim", "estimator", "mapper", "planner", "controller"):
        assert mcap_is_complete(out / f"{name}.mcap") and rrd_verifies(out / f"{name}.rrd"), name
    # the supervisor's own were cut off; recovery mends them, keeping the originals
    assert not mcap_is_complete(out / "supervisor.mcap")
    assert recover_mcap(out / "supervisor.mcap") >= 1 and (out / "supervisor.partial").exists()
    assert recover_rrd(out / "supervisor.rrd") and (out / "supervisor.partial.rrd").exists()
    assert rrd_verifies(out / "supervisor.rrd")
