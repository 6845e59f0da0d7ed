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
