"""Who may speak on the bus: the pipeline split across two hosts (network namespaces) over TLS
with mutual authentication and access control. A peer whose certificate a wrong CA signed is
refused; a peer holding the estimator's valid certificate forges cmd_vel all run long, and the sim
never drives by it. Throw-away certificates, one per process (common name = its name)."""

from __future__ import annotations

import json

from tests.integration.tls_hosts import Hosts, make_pki, stop, tls_flags, wait_for_run_folder

SCENARIO = "study"  # ~2 m down an aisle: the shortest run that plans, maps and drives


def test_split_run_over_tls_refuses_a_wrong_ca_and_ignores_a_forged_cmd_vel(tmp_path):
    pki = make_pki(tmp_path / "pki")
    tls = tls_flags(pki)
    out = tmp_path / "run"
    with Hosts("a", "b") as hosts:
        hosts.link("a", "b")
        a, b = hosts.addr[("a", "b")], hosts.addr[("b", "a")]
        endpoint = f"tcp/{a}:7447"  # becomes tls/ with the --tls-* flags
        procs = []
        try:
            supervisor = hosts.popen("a", "-m", "zenav.processes.supervisor", "run", "--out", str(out),
                                     "--quiet", "--scenario", SCENARIO, "--listen", endpoint,
                                     "--processes", "mapper,planner,controller", *tls)
            procs.append(supervisor)
            wait_for_run_folder(out, supervisor)
            intruder = hosts.popen("b", "tests/integration/intruder.py", endpoint, f"tcp/{b}:0",
                                   str(pki["cert"]).replace("{name}", "estimator"),
                                   str(pki["key"]).replace("{name}", "estimator"), str(pki["ca"]))
            procs.append(intruder)
            assert intruder.stdout.readline().strip() == "linked", "the intruder did not get on the bus"
            for name in ("sim", "estimator"):
                procs.append(hosts.popen("b", "-m", f"zenav.processes.{name}", "--connect", endpoint,
                                         "--listen", f"tcp/{b}:0", "--scenario", SCENARIO, "--out",
                                         str(out), *tls))
            # a second controller whose certificate the wrong CA signed: its handshakes fail
            wrong = hosts.popen("b", "-m", "zenav.processes.controller", "--connect", endpoint,
                                "--listen", f"tcp/{b}:0", "--scenario", SCENARIO, "--tls-cert",
                                str(pki["wrong_cert"]), "--tls-key", str(pki["wrong_key"]),
                                "--tls-ca", str(pki["ca"]))
            procs.append(wrong)
            _, wrong_err = wrong.communicate(timeout=60)
            stdout, stderr = supervisor.communicate(timeout=240)
            intruder.send_signal(2)
            seen, intruder_err = intruder.communicate(timeout=30)
            for p in procs[2:4]:
                p.communicate(timeout=60)
        finally:
            stop(*procs)
    assert wrong.returncode == 2 and "no zenoh peer answered" in wrong_err, wrong_err
    assert supervisor.returncode == 0, stdout + stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0
    # the forged commands (reverse at 2.5 rad/s, for every tick ahead of the controller) never
    # moved the robot: it drove the plan, as a run without them does (0.03 m, 4.5 s sim time)
    assert summary["path"]["reference_dev_max_m"] < 0.15, summary["path"]
    assert summary["path"]["completion_time_s"] < 8.0, summary["path"]
    counts = json.loads(seen.strip().splitlines()[-1]) if seen.strip() else {}
    # the intruder was on the bus all along (authenticated, subscribed, sending)
    assert counts.get("clocks", 0) >= 200 and counts["sent"] >= 600, (counts, intruder_err)
