"""TLS with mutual authentication and access control (common/runtime/security.py) on loopback,
with throw-away certificates: who links, whose cmd_vel arrives; the rules' keys are the bus's."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import pytest

from tests.integration.tls_hosts import ENV, REPO, make_pki
from zenav.common.errors import BusError, ConfigError
from zenav.common.protocol import messages
from zenav.common.protocol.codec import encode
from zenav.common.protocol.topics import TOPICS
from zenav.common.runtime.bus import Bus, wait_until_matched
from zenav.common.runtime.security import (Link, Tls, access_control, add_link_flags, owned_keys,
                                            tls_files)
from zenav.common.runtime.spawn import free_port


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return make_pki(tmp_path_factory.mktemp("pki"))


def _tls(pki, name: str, wrong: bool = False) -> Link:
    if wrong:
        return Link(Tls(pki["wrong_cert"], pki["wrong_key"], pki["ca"]))
    return Link(tls_files(str(pki["cert"]), str(pki["key"]), str(pki["ca"]), name))


def test_the_rules_name_the_keys_the_bus_puts_on():
    keys = owned_keys("carter", 0)
    with Bus.open(listen=[f"tcp/127.0.0.1:{free_port()}"]) as bus:
        assert keys["controller"] == [bus.wire_key("events"), bus.wire_key("cmd_vel")]
        for t in TOPICS.values():
            assert bus.wire_key(t.name) in keys[t.publisher]
    assert bus.wire_key("cmd_vel") not in keys["estimator"] + keys["sim"] + keys["supervisor"]
    acl = access_control("carter")
    assert acl["enabled"] and acl["default_permission"] == "deny"


def test_only_the_owner_cmd_vel_reaches_the_sim_and_bad_certificates_never_link(pki):
    port = free_port()
    got: list[bytes] = []
    with Bus.open(listen=[f"tcp/127.0.0.1:{port}"], link=_tls(pki, "sim")) as sim:
        sim.subscribe("cmd_vel", got.append)
        for name, expect in (("controller", 1), ("estimator", 0)):
            with Bus.open([f"tcp/127.0.0.1:{port}"], link=_tls(pki, name)) as peer:
                pub = peer.publisher("cmd_vel")
                assert wait_until_matched([pub], 5.0)  # the sim's subscription reached the peer
                pub.put(encode(messages.twist_stamped(0, 0.1, 0.0), TOPICS["cmd_vel"].msgtype))
                time.sleep(0.3)
            assert len(got) == expect, name
            got.clear()
        with pytest.raises(BusError, match="no zenoh peer answered"):
            Bus.open([f"tcp/127.0.0.1:{port}"], link=_tls(pki, "controller", wrong=True), connect_timeout_s=1)
        with pytest.raises(BusError, match="no zenoh peer answered"):
            Bus.open([f"tls/127.0.0.1:{port}"], connect_timeout_s=1)  # no certificate at all


def test_tls_flags_are_checked_in_one_line(pki, tmp_path):
    assert tls_files(None, None, None, "sim") is None
    with pytest.raises(ConfigError, match="--tls-key, --tls-ca missing"):
        tls_files("a.pem", None, None, "sim")
    with pytest.raises(ConfigError, match="no such file"):
        tls_files(str(tmp_path / "{name}.pem"), str(pki["key"]), str(pki["ca"]), "sim")
    link = _tls(pki, "sim")
    assert link.tls.cert.name == "sim.pem"
    assert link.endpoints(["tcp/10.0.0.1:7447", "tls/[::1]:0"]) == ["tls/10.0.0.1:7447", "tls/[::1]:0"]
    with pytest.raises(ConfigError, match="only tcp"):
        link.endpoints(["udp/10.0.0.1:7447"])
    assert Link().endpoints(["udp/10.0.0.1:7447"]) == ["udp/10.0.0.1:7447"]
    p = argparse.ArgumentParser()
    p.add_argument("--connect", action="append", default=[])
    p.add_argument("--namespace", default="carter")
    p.add_argument("--domain-id", type=int, default=0)
    add_link_flags(p)
    with pytest.raises(ConfigError, match="--client needs --connect"):
        Link.from_args(p.parse_args(["--client"]), "sim")
    assert Link.from_args(p.parse_args(["--client", "--connect", "tcp/r:7447"]), "sim").mode == "client"


def test_router_exits_2_in_one_line_when_its_port_is_taken():
    port = free_port()
    cmd = [sys.executable, "-c", "import sys; from zenav.processes.cli import main; sys.exit(main(sys.argv[1:]))",
           "router", "--listen", f"tcp/127.0.0.1:{port}"]
    first = subprocess.Popen(cmd, cwd=REPO, env=ENV, stderr=subprocess.PIPE, text=True)
    try:
        assert "listening on" in first.stderr.readline()
        second = subprocess.run(cmd, check=False, cwd=REPO, env=ENV, capture_output=True, text=True, timeout=30)
        assert second.returncode == 2
        assert len(second.stderr.strip().splitlines()) == 1 and "in use" in second.stderr, second.stderr
        first.send_signal(2)
        assert first.wait(timeout=10) == 0
    finally:
        if first.poll() is None:
            first.kill()
        first.communicate()
