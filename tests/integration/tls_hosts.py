"""What the TLS and router tests share: throw-away certificates (openssl) and Linux network
namespaces joined by veth pairs.

Needs root and iproute2 (CI runs as root on a machine that has both) and the openssl command."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Self

from zenav.common.protocol.topics import PROCESSES, SUPERVISOR
from zenav.common.runtime.security import ROUTER

REPO = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, RERUN_ANALYTICS="0")
NAMES = (*PROCESSES, SUPERVISOR, ROUTER)


def _openssl(*args: str) -> None:
    done = subprocess.run(["openssl", *args], check=False, capture_output=True, text=True)
    assert done.returncode == 0, f"openssl {' '.join(args[:2])}: {done.stderr.strip()}"


def make_ca(folder: Path, name: str) -> Path:
    """A self-signed CA `folder/<name>.pem` (key beside it), valid one day."""
    folder.mkdir(parents=True, exist_ok=True)
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", str(folder / f"{name}.key"), "-out", str(folder / f"{name}.pem"), "-days", "1",
             "-subj", f"/CN={name}")
    return folder / f"{name}.pem"


def make_cert(folder: Path, ca: Path, name: str) -> tuple[Path, Path]:
    """`folder/<name>.pem` and `.key`: common name `name`, signed by `ca`, for both ends of a link."""
    folder.mkdir(parents=True, exist_ok=True)
    cert, key, csr, ext = (folder / f"{name}{s}" for s in (".pem", ".key", ".csr", ".ext"))
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout",
             str(key), "-out", str(csr), "-subj", f"/CN={name}")
    ext.write_text(f"subjectAltName=DNS:{name}\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature\n"
                   "extendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca.with_suffix(".key")),
             "-CAcreateserial", "-out", str(cert), "-days", "1", "-extfile", str(ext))
    return cert, key


def make_pki(folder: Path) -> dict[str, Path]:
    """A CA with a certificate per process (and supervisor, router) under `folder/good`, and a
    wrong CA's certificate for the controller under `folder/wrong`; returns the paths as flags take
    them ({name} for the process's name)."""
    ca = make_ca(folder / "good", "ca")
    for name in NAMES:
        make_cert(folder / "good", ca, name)
    make_cert(folder / "wrong", make_ca(folder / "wrong", "ca"), "controller")
    return {"cert": folder / "good" / "{name}.pem", "key": folder / "good" / "{name}.key", "ca": ca,
            "wrong_cert": folder / "wrong" / "controller.pem", "wrong_key": folder / "wrong" / "controller.key"}


def tls_flags(pki: dict[str, Path]) -> list[str]:
    return ["--tls-cert", str(pki["cert"]), "--tls-key", str(pki["key"]), "--tls-ca", str(pki["ca"])]


def ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], check=False, capture_output=True, text=True)
    assert done.returncode == 0, f"ip {' '.join(args)}: {done.stderr.strip()}"


class Hosts:
    """Network namespaces, each a host; `link(a, b)` joins two with a veth pair on their own /24.
    No namespace forwards, so hosts reach only those they are linked to."""

    def __init__(self, *names: str):
        assert os.geteuid() == 0, "this test makes network namespaces: run it as root (CI does)"
        self.tag = f"zs{os.getpid() % 100000}"
        self.ns = {n: f"{self.tag}{n}" for n in names}
        self.addr: dict[tuple[str, str], str] = {}  # (host, peer) -> host's address on that link
        self._links = 0

    def __enter__(self) -> Self:
        try:
            for ns in self.ns.values():
                ip("netns", "add", ns)
                ip("-n", ns, "link", "set", "lo", "up")
        except BaseException:
            self.__exit__()
            raise
        return self

    def link(self, a: str, b: str) -> None:
        self._links += 1
        net = f"10.{200 + os.getpid() % 50}.{self._links}"
        va, vb = f"{self.tag}{a}{b}"[:15], f"{self.tag}{b}{a}"[:15]
        ip("link", "add", va, "type", "veth", "peer", "name", vb)
        for host, dev, peer, last in ((a, va, b, 1), (b, vb, a, 2)):
            ip("link", "set", dev, "netns", self.ns[host])
            ip("-n", self.ns[host], "addr", "add", f"{net}.{last}/24", "dev", dev)
            ip("-n", self.ns[host], "link", "set", dev, "up")
            self.addr[(host, peer)] = f"{net}.{last}"

    def __exit__(self, *exc) -> None:
        for ns in self.ns.values():  # a namespace's veth ends go with it
            subprocess.run(["ip", "netns", "del", ns], check=False, capture_output=True)

    def popen(self, host: str, *args: str) -> subprocess.Popen:
        """`python ARGS` on `host`, stdout and stderr piped."""
        return subprocess.Popen(["ip", "netns", "exec", self.ns[host], sys.executable, *args], cwd=REPO,
                                env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_run_folder(out: Path, supervisor: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Until the supervisor has emptied and marked its run folder: a process started elsewhere
    before that would see its recording deleted under it."""
    deadline = time.monotonic() + timeout_s
    while not (out / "summary.json").exists():
        assert supervisor.poll() is None, supervisor.communicate()[1]
        assert time.monotonic() < deadline, "the supervisor did not prepare its run folder"
        time.sleep(0.1)


def stop(*procs: subprocess.Popen) -> None:
    """Kill whatever is still running of procs and reap it (a test's finally)."""
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.communicate()
