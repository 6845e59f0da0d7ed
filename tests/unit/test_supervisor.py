"""The supervisor's logic without a bus: the restart policy, what the monitor makes of events and
tokens, the run's start-up checks, and the command line of a spawned process."""

from __future__ import annotations

import logging
import sys

import pytest

from zenav.common.errors import ZenavError
from zenav.common.protocol import messages
from zenav.common.protocol.codec import encode
from zenav.common.protocol.topics import PROCESSES, TOPICS
from zenav.common.runtime.spawn import process_command
from zenav.processes.supervisor.monitor import Monitor, died_at_start
from zenav.processes.supervisor.restart import MAX_RESTARTS, Restarts
from zenav.processes.supervisor.run import connect_endpoint, split_processes

LOG = logging.getLogger("test-supervisor")


class FakeProc:
    def __init__(self, returncode=None):
        self.returncode = returncode

    def poll(self):
        return self.returncode


class Drops:
    def __init__(self):
        self.keys: list[str] = []

    def drop(self, key: str, reason: str) -> None:
        self.keys.append(key)


def event(kind: str, **fields) -> bytes:
    return encode(messages.event(kind, 0, "controller", **fields), TOPICS["events"].msgtype)


def restarts_for(procs):
    spawned, rejoined = [], []

    def respawn(name, instance):
        spawned.append((name, instance))
        return FakeProc()

    return Restarts(procs, respawn, lambda: rejoined.append(True), LOG), spawned, rejoined


def test_a_crashed_planner_restarts_after_half_a_second_then_one_then_two():
    procs = {"planner": FakeProc(1)}
    restarts, spawned, _ = restarts_for(procs)
    now = 100.0
    for attempt, delay in enumerate((0.5, 1.0, 2.0), start=1):
        assert restarts.check_exits(now) is None
        restarts.respawn_due(now + delay - 1e-6)
        assert len(spawned) == attempt - 1
        restarts.respawn_due(now + delay)
        assert spawned[-1] == ("planner", attempt)
        procs["planner"].returncode = 1  # the new instance crashes too
        now += delay
    assert restarts.check_exits(now) == "planner crashed repeatedly"
    assert restarts.count["planner"] == MAX_RESTARTS


def test_the_run_cannot_outlive_the_sim():
    restarts, spawned, _ = restarts_for({"sim": FakeProc(-9)})
    assert restarts.check_exits(0.0) == "sim crashed"
    assert spawned == []


def test_a_restarted_process_that_is_ready_again_gets_the_goal_once():
    restarts, _, rejoined = restarts_for({"controller": FakeProc(1)})
    restarts.check_exits(0.0)
    restarts.respawn_due(1.0)
    assert restarts.awaiting_ready == {"controller"}
    restarts.rejoin(set())
    assert rejoined == []
    restarts.rejoin({"controller"})
    restarts.rejoin(set())
    assert rejoined == [True] and restarts.awaiting_ready == set()


def test_a_collision_outranks_an_arrival_heard_before_it():
    monitor = Monitor(Drops())
    assert monitor.end_kind() is None
    monitor.on_event(event("arrived"))
    monitor.on_event(event("collision", body="shelf"))
    assert monitor.end_kind() == "collision"


def test_the_current_goal_only_moves_forward():
    monitor = Monitor(Drops())
    for index in (1, 2, 1):
        monitor.on_event(event("waypoint", index=index))
    assert monitor.goal_index == 2 and not monitor.ended.is_set()


def test_garbage_on_events_is_counted_and_dropped():
    drops = Drops()
    monitor = Monitor(drops)
    monitor.on_event(b"\x00garbage")
    assert drops.keys == ["events"] and monitor.events == []


def gt(tick: int, x: float) -> bytes:
    return encode(messages.odometry(tick * 10**9 // 60, x, 0.0, 0.0, 0.0, 0.0), TOPICS["ground_truth/odom"].msgtype)


def test_ground_truth_is_the_newest_that_decodes_and_garbage_is_counted():
    drops = Drops()
    monitor = Monitor(drops)
    assert monitor.gt is None
    monitor.on_gt(gt(1, 1.0))
    monitor.on_gt(gt(2, 2.0))
    assert monitor.gt[1][0] == 2.0 and monitor.gt[0] == 2 * 10**9 // 60
    monitor.on_gt(gt(3, 3.0))
    monitor.on_gt(b"\x00garbage")  # the newest does not decode: the one before it does
    assert monitor.gt[1][0] == 3.0 and drops.keys == ["ground_truth/odom"]
    monitor.on_gt(b"\x00garbage")
    with monitor.lock:  # read under the monitor's lock, as the summary does
        assert monitor.gt[1][0] == 3.0 and len(drops.keys) == 2


def test_a_vanished_token_is_reported_once_and_only_after_it_was_alive():
    monitor = Monitor(Drops())
    monitor.on_alive("mapper", False)
    monitor.on_alive("estimator", True)
    monitor.on_alive("estimator", False)
    assert monitor.newly_vanished() == ["estimator"]
    assert monitor.newly_vanished() == []


def test_processes_flag_splits_local_from_remote_and_rejects_unknown_names():
    local, remote = split_processes(" sim, estimator ,")
    assert local == ["sim", "estimator"] and remote == [n for n in PROCESSES if n not in local]
    with pytest.raises(ZenavError, match="--processes: unknown bogus"):
        split_processes("sim,bogus")


def test_local_processes_connect_to_loopback_when_the_supervisor_listens_on_any():
    assert connect_endpoint("tcp/0.0.0.0:7447") == "tcp/127.0.0.1:7447"
    assert connect_endpoint("tcp/[::]:7447") == "tcp/[::1]:7447"


def test_a_spawned_process_gets_every_flag_of_the_run():
    cmd = process_command("mapper", "s.toml", "tcp/127.0.0.1:1", "ekf", "/out", "rid", "carter",
                          ["a.b=1"], instance=2, seed=7, realtime=True, no_record=True)
    assert cmd[:3] == [sys.executable, "-m", "zenav.processes.mapper"]
    assert " ".join(cmd[3:]) == ("--scenario s.toml --connect tcp/127.0.0.1:1 --drive-with ekf --out /out "
                                 "--recording-id rid --namespace carter --instance 2 --domain-id 0 --set a.b=1 "
                                 "--seed 7 --realtime --no-record")
    ros = process_command("sim", "s.toml", "tcp/127.0.0.1:1", "ekf", "/out", "rid", "carter", domain_id=3,
                          ros2="tcp/localhost:7447")
    assert ros[ros.index("--domain-id") + 1] == "3" and ros[ros.index("--ros2") + 1] == "tcp/localhost:7447"


def test_a_signal_death_during_start_up_is_restarted_and_an_error_exit_ends_the_run():
    procs = {"sim": FakeProc(), "planner": FakeProc(-9), "mapper": FakeProc()}
    restarts, spawned, _ = restarts_for(procs)
    last_line = {"mapper": "OSError: [Errno 28] No space left on device"}.get
    assert not died_at_start(procs, restarts, LOG, 10.0, last_line)  # SIGKILLed: a restart is due
    assert not died_at_start(procs, restarts, LOG, 10.5, last_line)
    assert spawned == [("planner", 1)] and procs["planner"].poll() is None
    procs["mapper"].returncode = 1  # an error exit: the run cannot start
    assert died_at_start(procs, restarts, LOG, 11.0, last_line)
    procs["mapper"].returncode, procs["sim"].returncode = None, -9  # the physics cannot be re-joined
    assert died_at_start(procs, restarts, LOG, 12.0, last_line)


def test_an_error_exit_during_start_up_is_named_with_its_last_log_line(caplog):
    procs = {"mapper": FakeProc(1)}
    restarts, spawned, _ = restarts_for(procs)
    with caplog.at_level(logging.ERROR, logger=LOG.name):
        assert died_at_start(procs, restarts, LOG, 0.0, lambda name: "OSError: disk full")
    assert "mapper exited during start-up (code 1): OSError: disk full" in caplog.text
    assert not spawned
