"""Faults before a run gets going: a process killed by a signal during start-up is restarted like any
other, one that exits with an error ends the run naming it and its error; a bad flag to any
command, a port in use, an unwritable folder or an unreachable endpoint is one line and exit 2."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from zenav.common.recording.reader import read_mcap
from tests.integration.runs import no_run_left_behind  # noqa: F401 - a fixture, autouse
from tests.integration.runs import ENV, REPO, pids_of, start_run, wait_for_new_pid

SHORT = ("--set", "time_limit_s=3")  # a golden-sized run: it ends on its time limit

# Started on PYTHONPATH, this makes the mapper (and only it) fail as it starts, the way a process
# that cannot open a device or a file would: one line on stderr and a non-zero exit.
FAILING_MAPPER = """
import os, sys
if b"zenav.processes.mapper" in open("/proc/self/cmdline", "rb").read():
    print("OSError: the mapper cannot open its device", file=sys.stderr, flush=True)
    os._exit(3)
"""


def test_a_process_killed_by_a_signal_during_start_up_is_restarted_like_any_other(tmp_path):
    out = tmp_path / "startup_kill"
    proc = start_run(out, *SHORT)
    try:
        pid = wait_for_new_pid(f"zenav.processes.planner .*{out}", set(), 60.0)
        assert pid is not None, "the planner never started"
        time.sleep(0.5)  # it is importing or in its mesh barrier
        started = (out / "sim.log").exists() and "all processes ready" in (out / "sim.log").read_text()
        os.kill(pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert not started, "the run had started before the kill"
    assert "planner exited (code -9); restart 1/3 in 0.5 s" in stderr, stderr
    assert "during start-up" not in stderr, stderr
    summary = json.loads((out / "summary.json").read_text())
    # the run went on to its time limit, planned by the restarted planner
    assert summary["outcome"] == "timeout" and summary["collisions"] == 0, summary["outcome"]
    assert proc.returncode == 1  # a timeout is not an arrival
    assert any(topic.endswith("/plan") for topic, _, _, _ in read_mcap(out / "planner.1.mcap"))


def test_a_process_that_exits_with_an_error_during_start_up_ends_the_run_naming_it(tmp_path):
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(FAILING_MAPPER)
    out = tmp_path / "startup_error"
    env = dict(ENV, PYTHONPATH=str(hook))
    done = subprocess.run([sys.executable, "-m", "zenav.processes.supervisor", "run", "--out", str(out),
                           "--quiet", *SHORT], cwd=REPO, env=env, capture_output=True, text=True, timeout=180)
    assert done.returncode == 1, done.stdout + done.stderr
    assert ("mapper exited during start-up (code 3): OSError: the mapper cannot open its device"
            in done.stderr), done.stderr
    assert "restart" not in done.stderr, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "start failed" and summary["reached_goal"] is False
    assert not pids_of(f"zenav.processes.* .*{out}"), "processes outlived the run"


def zenav(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "import sys; from zenav.processes.cli import main; "
                           "sys.exit(main())", *args], cwd=REPO, env=ENV, capture_output=True, text=True,
                          timeout=timeout)


def one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    return lines[0]


@pytest.mark.parametrize("command", ["run", "scenarios", "process sim", "process estimator", "process mapper",
                                     "process planner", "process controller", "compare", "sweep", "replay",
                                     "diff a b", "bench"])
def test_a_bad_flag_is_one_line_on_stderr_and_exit_2(command, capsys):
    from zenav.processes.cli import main

    try:  # in this process: every command parses its flags before it does anything else
        code = main([*command.split(), "--no-such-flag"])
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    line = one_line(capsys.readouterr().err)
    prog = "zenav diff" if command.startswith("diff") else f"zenav {command}"
    assert line.startswith(f"{prog}: ") and "--no-such-flag" in line, line


def test_a_bad_flag_value_is_one_line_too():
    result = zenav("run", "--seed", "seven")
    assert result.returncode == 2
    assert one_line(result.stderr).startswith("zenav run: error: argument --seed: invalid int value")


def test_a_port_in_use_exits_2_with_one_line(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        result = zenav("run", "--out", str(tmp_path / "r"), "--listen", f"tcp/127.0.0.1:{port}")
    assert result.returncode == 2
    assert "cannot open zenoh session" in one_line(result.stderr)


def test_an_unwritable_output_folder_exits_2_with_one_line():
    result = zenav("run", "--out", "/proc/zenav-cannot-write-here")
    assert result.returncode == 2
    assert "zenav run:" in one_line(result.stderr)


def test_an_unreachable_endpoint_exits_2_with_one_line():
    result = zenav("process", "estimator", "--connect", "tcp/127.0.0.1:1")
    assert result.returncode == 2
    assert "no zenoh peer answered at tcp/127.0.0.1:1" in one_line(result.stderr)
    assert not pids_of("zenav.processes.estimator --connect tcp/127.0.0.1:1")

