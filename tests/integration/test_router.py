"""A run through a zenoh router (`zenav router`) only: the sim on one host, the supervisor and the
other processes on another, each host linked to the router's host and not to each other (no
namespace forwards), every process in client mode, over TLS with access control."""

from __future__ import annotations

import json

from tests.integration.tls_hosts import Hosts, make_pki, stop, tls_flags, wait_for_run_folder

SCENARIO = "study"
ROUTER = ["-c", "import sys; from zenav.processes.cli import main; sys.exit(main(sys.argv[1:]))", "router"]


def test_a_run_whose_hosts_reach_each_other_only_through_a_router(tmp_path):
    pki = make_pki(tmp_path / "pki")
    tls = tls_flags(pki)
    out = tmp_path / "run"
    with Hosts("a", "r", "b") as hosts:
        hosts.link("a", "r")
        hosts.link("b", "r")
        procs = []
        try:
            router = hosts.popen("r", *ROUTER, "--listen", "tcp/0.0.0.0:7447", *tls)
            procs.append(router)
            assert "listening on tls/0.0.0.0:7447" in router.stderr.readline(), "the router did not start"
            supervisor = hosts.popen("a", "-m", "zenav.processes.supervisor", "run", "--out", str(out),
                                     "--quiet", "--scenario", SCENARIO, "--client", "--connect",
                                     f"tcp/{hosts.addr[('r', 'a')]}:7447",
                                     "--processes", "estimator,mapper,planner,controller", *tls)
            procs.append(supervisor)
            wait_for_run_folder(out, supervisor)
            sim = hosts.popen("b", "-m", "zenav.processes.sim", "--client", "--connect",
                              f"tcp/{hosts.addr[('r', 'b')]}:7447", "--scenario", SCENARIO, "--out",
                              str(out), *tls)
            procs.append(sim)
            stdout, stderr = supervisor.communicate(timeout=240)
            _, sim_err = sim.communicate(timeout=60)
            router.send_signal(2)
            router.communicate(timeout=30)
        finally:
            stop(*procs)
    assert supervisor.returncode == 0, stdout + stderr + sim_err
    assert sim.returncode == 0, sim_err
    assert router.returncode == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0
    assert summary["process_stats"]["sim"]["ticks"] > 200, summary["process_stats"]["sim"]


def test_the_router_forwards_every_sample_of_a_burst(tmp_path):
    """The router keeps zenoh's own runtimes (Bus.open one_runtime=False): with its sending on the
    same single thread as its receiving, a forward that waited for room in a send queue waited for
    itself, and a burst from one client reached the other a few samples at a time."""
    import subprocess
    import sys
    import threading
    import time

    import zenoh

    from zenav.common.runtime.spawn import free_port

    port = free_port()
    router = subprocess.Popen([sys.executable, *ROUTER, "--listen", f"tcp/127.0.0.1:{port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    sessions = []
    try:
        assert "listening on" in router.stderr.readline(), "the router did not start"

        def client():
            conf = zenoh.Config()
            conf.insert_json5("mode", '"client"')
            conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
            sessions.append(zenoh.open(conf))
            return sessions[-1]

        sender, receiver = client(), client()
        got, done, n = [], threading.Event(), 3000

        def on_sample(sample):
            got.append(1)
            if len(got) == n:
                done.set()

        sub = receiver.declare_subscriber("burst/x", on_sample)
        pub = sender.declare_publisher("burst/x", congestion_control=zenoh.CongestionControl.BLOCK,
                                       priority=zenoh.Priority.REAL_TIME, express=True)
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        for _ in range(n):
            pub.put(bytes(200))
        assert done.wait(20), f"{len(got)} of {n} samples came through the router"
        sub.undeclare()
        pub.undeclare()
    finally:
        for s in sessions:
            s.close()
        router.send_signal(2)
        router.communicate(timeout=30)
