"""Starting and stopping the pipeline's processes as children of this one.

A child is `python -m zenav.processes.<name> FLAGS` on this interpreter, in its own session, with its
output in a log file, and it gets SIGINT when its parent dies (even by SIGKILL): no process is left
running, and each still finishes its recording.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable

_LIBC = ctypes.CDLL("libc.so.6", use_errno=True)  # loaded here: no dlopen in a forked child
PR_SET_PDEATHSIG = 1


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on now, for a zenoh endpoint `tcp/HOST:PORT`."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def process_command(name: str, scenario: str, connect: str, drive_with: str, out: str,
                    recording_id: str, namespace: str, sets: Iterable[str] = (), instance: int = 0,
                    seed: int | None = None, realtime: bool = False,
                    no_record: bool = False, domain_id: int = 0, ros2: str | None = None,
                    viewer: str | None = None) -> list[str]:
    """The command line of one pipeline process, with the flags every process takes."""
    cmd = [sys.executable, "-m", f"zenav.processes.{name}", "--scenario", scenario, "--connect", connect,
           "--drive-with", drive_with, "--out", out, "--recording-id", recording_id,
           "--namespace", namespace, "--instance", str(instance), "--domain-id", str(domain_id)]
    if ros2:
        cmd += ["--ros2", ros2]
    for item in sets:
        cmd += ["--set", item]
    if seed is not None:
        cmd += ["--seed", str(seed)]
    if realtime:
        cmd.append("--realtime")
    if no_record:
        cmd.append("--no-record")
    if viewer:
        cmd += ["--viewer", viewer]
    return cmd


AUTOGROUP_TRIES = 20  # 50 ms apart


def autogroup_nice(nice: int) -> None:
    """The niceness of this process's autogroup (the kernel's scheduling group of a session): a
    child started in a session of its own (start_new_session) is alone in its group, and where
    autogroups are on (kernel.sched_autogroup_enabled) the CPU is shared between groups by the
    group's niceness, the process's own only ranking its threads (sched(7)); os.nice alone then
    leaves it as it was against the other processes. No autogroups, nothing to do.

    Without CAP_SYS_ADMIN the kernel takes one such write a tenth of a second, machine-wide
    (EAGAIN otherwise): the supervisor starts four processes at once, so a refused write is tried
    again for up to a second."""
    try:
        fd = os.open("/proc/self/autogroup", os.O_WRONLY)
    except OSError:
        return
    try:
        for _ in range(AUTOGROUP_TRIES):
            try:
                os.write(fd, str(nice).encode())
                return
            except BlockingIOError:  # EAGAIN: another group's niceness was set just now
                time.sleep(0.05)
            except OSError:
                return  # a niceness this user may not set: the process's own still ranks its threads
    finally:
        os.close(fd)


def die_with_parent() -> None:
    """In the child before exec: SIGINT when the parent dies, so the child finishes its recording."""
    _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGINT)


def start(cmd: list[str], logf, nice: int = 0) -> subprocess.Popen:
    """Run cmd with stdout and stderr into the open file logf (the child keeps its copy), at the
    given niceness, dying with this process."""
    # its own process group: Ctrl-C on the terminal reaches the parent, which stops the rest
    # headless offscreen GL for the sim's camera, chosen before mujoco is imported (a user's wins)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}

    def child() -> None:
        die_with_parent()
        if nice:
            os.nice(nice)
            autogroup_nice(nice)

    # preexec_fn in a threaded parent: child() takes no lock, it only makes system calls
    return subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT, start_new_session=True, env=env,
                            preexec_fn=child)  # noqa: PLW1509


def stop_all(procs: dict[str, subprocess.Popen], grace_s: float,
             on_kill: Callable[[str], None] | None = None) -> None:
    """SIGINT to every child still running (each finishes its MCAP and Rerun footer), then up to
    grace_s [s] for all of them together; one still running then is killed, after on_kill(name)
    when given."""
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace_s
    for name, p in procs.items():
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            if on_kill is not None:
                on_kill(name)
            p.kill()
            p.wait()
