"""Processes on other hosts: the sim in one Linux network namespace, everything else in another,
joined by a veth pair, over zenoh TCP only; the link is cut for 2 s mid-run and the run goes on.

Needs root and iproute2 (CI runs as root on a machine that has both)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from tests.integration.runs import corridor

REPO = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, RERUN_ANALYTICS="0")


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True)


class TwoHosts:
    """Namespaces `a` (10.203.<n>.1) and `b` (10.203.<n>.2), a veth pair between them."""

    def __init__(self):
        n = os.getpid() % 250 + 1
        self.a, self.b = f"zenav{os.getpid()}a", f"zenav{os.getpid()}b"
        self.va, self.vb = f"zv{os.getpid()}a"[:15], f"zv{os.getpid()}b"[:15]
        self.addr_a, self.addr_b = f"10.203.{n}.1", f"10.203.{n}.2"

    def __enter__(self) -> TwoHosts:
        ip("netns", "add", self.a)
        ip("netns", "add", self.b)
        ip("link", "add", self.va, "type", "veth", "peer", "name", self.vb)
        ip("link", "set", self.va, "netns", self.a)
        ip("link", "set", self.vb, "netns", self.b)
        ip("-n", self.a, "addr", "add", f"{self.addr_a}/24", "dev", self.va)
        ip("-n", self.b, "addr", "add", f"{self.addr_b}/24", "dev", self.vb)
        for ns, dev in ((self.a, self.va), (self.b, self.vb)):
            ip("-n", ns, "link", "set", dev, "up")
            ip("-n", ns, "link", "set", "lo", "up")
        return self

    def __exit__(self, *exc) -> None:
        for ns in (self.a, self.b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)

    def popen(self, ns: str, *args: str) -> subprocess.Popen:
        return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *args], cwd=REPO, env=ENV,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def link(self, up: bool) -> None:
        ip("-n", self.a, "link", "set", self.va, "up" if up else "down")


def test_sim_on_another_host_reaches_the_goal_through_a_2_s_link_cut(tmp_path):
    assert os.geteuid() == 0, "this test makes network namespaces: run it as root (CI does)"
    out = tmp_path / "two_hosts"
    scenario = str(corridor(tmp_path))
    with TwoHosts() as hosts:
        endpoint = f"tcp/{hosts.addr_a}:7447"
        supervisor = hosts.popen(hosts.a, "-m", "zenav.processes.supervisor", "run", "--out", str(out),
                                 "--quiet", "--listen", endpoint, "--scenario", scenario,
                                 "--processes", "estimator,mapper,planner,controller")
        time.sleep(2.0)
        sim = hosts.popen(hosts.b, "-m", "zenav.processes.sim", "--connect", endpoint, "--listen",
                          f"tcp/{hosts.addr_b}:0", "--scenario", scenario, "--out", str(out))
        try:
            # the sim started by hand logs to its terminal; that it is driving shows in its MCAP
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and _size(out / "sim.mcap") < 100_000:
                time.sleep(0.2)
            assert _size(out / "sim.mcap") >= 100_000, "the split run did not start"
            hosts.link(up=False)
            time.sleep(2.0)
            hosts.link(up=True)
            stdout, stderr = supervisor.communicate(timeout=400)
            sim_out, sim_err = sim.communicate(timeout=60)
        finally:
            for p in (supervisor, sim):
                if p.poll() is None:
                    p.kill()
                    p.communicate()
    assert supervisor.returncode == 0, stdout + stderr + sim_err
    assert sim.returncode == 0, sim_err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0
    stats = summary["process_stats"]["sim"]
    # the cut stalled the lockstep loop (sim time froze, so the robot stood still) and it resumed
    assert stats["tick_latency_ms"]["max"] >= 1500, stats["tick_latency_ms"]


def _size(path: Path) -> int:
    return path.stat().st_size if path.exists() else 0
