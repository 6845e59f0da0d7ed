"""Who may speak on the bus: zenoh's TLS transport with mutual authentication, its access control,
and client mode for a run that reaches its hosts only through a router (`zenav router`).

With `--tls-cert/--tls-key/--tls-ca` every endpoint becomes `tls/<host>:<port>` and each side of a
link must present a certificate signed by the CA; a peer without one never links. A certificate's
common name is the process's name (sim, estimator, ..., supervisor, router); `{name}` in a path
stands for it, so one pair of flags serves every process a supervisor starts. Zenoh's access
control then admits, from a peer presenting the certificate of process P, only puts on the topics
P owns (topics.py's `publisher` field) and `events`, which every process publishes; every other
kind of message (subscriptions, liveliness, queries) from any of the run's certificates, and puts
relayed by the router. Anything else, an unknown common name included, is denied. The rules are
enforced where messages come in, so the sim drops a `cmd_vel` from a peer holding the estimator's
certificate. Server names are not checked against the endpoint's host (`verify_name_on_connect`
off): the CA and the common name say who a peer is, not its address.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

from zenav.common.errors import ConfigError
from zenav.common.protocol import ros2
from zenav.common.protocol.topics import DEFAULT_NAMESPACE, PROCESSES, SUPERVISOR, TOPICS, substreams

ROUTER = "router"  # the common name of `zenav router`'s certificate
EVERYONE_PUBLISHES = ("events",)  # any process may announce (arrived, waypoint, shutdown, ...)
# what a run's processes do besides publishing; allowed both ways for every certificate of the run
_OTHER_MESSAGES = ["declare_subscriber", "declare_queryable", "query", "reply", "liveliness_token",
                   "liveliness_query", "declare_liveliness_subscriber"]
_DATA_MESSAGES = ["put", "delete"]


def add_link_flags(p: argparse.ArgumentParser) -> None:
    """--tls-cert/--tls-key/--tls-ca and --client, on `zenav run` and `zenav process`."""
    add_tls_flags(p)
    p.add_argument("--client", action="store_true",
                   help="zenoh client mode: reach the other processes only through the router at "
                        "--connect (zenav router), for hosts that cannot reach each other directly")


def add_tls_flags(p: argparse.ArgumentParser) -> None:
    """--tls-cert/--tls-key/--tls-ca (`zenav router` takes these alone)."""
    p.add_argument("--tls-cert", default=None, metavar="PEM",
                   help="this process's TLS certificate, common name = the process's name; {name} in "
                        "the path stands for it (turns TLS with mutual authentication on; docs/security.md)")
    p.add_argument("--tls-key", default=None, metavar="PEM", help="its private key; {name} as above")
    p.add_argument("--tls-ca", default=None, metavar="PEM", help="the CA every peer's certificate is signed by")


@dataclass(frozen=True)
class Tls:
    """The files of one process's TLS identity."""

    cert: Path
    key: Path
    ca: Path


@dataclass(frozen=True)
class Link:
    """How a session links: TLS and access control (when `tls`); zenoh mode peer, client or router."""

    tls: Tls | None = None
    mode: str = "peer"
    namespace: str = DEFAULT_NAMESPACE
    domain_id: int = ros2.DEFAULT_DOMAIN_ID

    @classmethod
    def from_args(cls, args: argparse.Namespace, name: str) -> Link:
        """From the flags, for the process `name`; ConfigError on a partial set or a missing file."""
        if args.client and not args.connect:
            raise ConfigError("--client needs --connect ENDPOINT, the router's (zenav router)")
        mode = "client" if args.client else "peer"
        return cls(tls_files(args.tls_cert, args.tls_key, args.tls_ca, name), mode, args.namespace,
                   args.domain_id)

    def endpoints(self, endpoints: list[str]) -> list[str]:
        """With TLS, tcp/ endpoints become tls/ ones; anything but tcp/ or tls/ is refused then."""
        if self.tls is None:
            return list(endpoints)
        out = []
        for e in endpoints:
            proto, sep, addr = e.partition("/")
            if not sep or proto not in ("tcp", "tls"):
                raise ConfigError(f"endpoint {e!r}: with --tls-* only tcp/HOST:PORT or tls/HOST:PORT")
            out.append(f"tls/{addr}")
        return out

    def apply(self, conf, connect: list[str], listen: list[str]) -> None:
        """Set mode, endpoints, TLS and access control on a zenoh.Config (peer mode before)."""
        conf.insert_json5("mode", json.dumps(self.mode))
        if self.mode == "client":
            listen = []  # a client listens nowhere: everything goes through its router
        conf.insert_json5("connect/endpoints", json.dumps(self.endpoints(connect)))
        conf.insert_json5("listen/endpoints", json.dumps(self.endpoints(listen)))
        if self.tls is None:
            return
        t = self.tls
        for key, value in (("root_ca_certificate", str(t.ca)), ("listen_certificate", str(t.cert)),
                           ("listen_private_key", str(t.key)), ("connect_certificate", str(t.cert)),
                           ("connect_private_key", str(t.key)), ("enable_mtls", True),
                           ("verify_name_on_connect", False)):
            conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
        conf.insert_json5("access_control", json.dumps(access_control(self.namespace, self.domain_id)))


def tls_files(cert: str | None, key: str | None, ca: str | None, name: str) -> Tls | None:
    """The three files for process `name` ({name} substituted), None when no flag is given."""
    given = {"--tls-cert": cert, "--tls-key": key, "--tls-ca": ca}
    if not any(given.values()):
        return None
    missing = [flag for flag, value in given.items() if not value]
    if missing:
        raise ConfigError(f"{', '.join(missing)} missing: TLS needs --tls-cert, --tls-key and --tls-ca")
    paths = {flag: Path(value.replace("{name}", name)).resolve() for flag, value in given.items()}
    for flag, path in paths.items():
        if not path.is_file():
            raise ConfigError(f"{flag} {path}: no such file")
    return Tls(paths["--tls-cert"], paths["--tls-key"], paths["--tls-ca"])


def child_flags(args: argparse.Namespace) -> list[str]:
    """The link flags a supervisor hands to each process it starts (paths as given, {name} kept)."""
    flags = []
    for flag, value in (("--tls-cert", args.tls_cert), ("--tls-key", args.tls_key), ("--tls-ca", args.tls_ca)):
        if value:
            flags += [flag, str(Path(value).resolve())]  # the child's working folder may differ
    return flags + (["--client"] if args.client else [])


def owned_keys(namespace: str, domain_id: int) -> dict[str, list[str]]:
    """Per process (and the supervisor): the data keys it may put on, from topics.py's owner table."""
    keys = {p: [] for p in (*PROCESSES, SUPERVISOR)}
    for t in TOPICS.values():
        for owner in (keys if t.name in EVERYONE_PUBLISHES else [t.publisher]):
            key = ros2.topic_key(domain_id, namespace, t.name, t.msgtype)
            keys[owner] += [key, *(f"{key}/{s.chunk}" for s in substreams(t.name))]  # and its sub-streams
    return keys


def access_control(namespace: str, domain_id: int = ros2.DEFAULT_DOMAIN_ID) -> dict:
    """zenoh's `access_control` section: deny by default; a subject per certificate common name."""
    rules = [{"id": "other", "messages": _OTHER_MESSAGES, "flows": ["ingress", "egress"],
              "permission": "allow", "key_exprs": ["**"]},
             # what this session sends is its own business; the receiver's ingress rules decide
             {"id": "send", "messages": _DATA_MESSAGES, "flows": ["egress"], "permission": "allow",
              "key_exprs": ["**"]},
             {"id": "relay", "messages": _DATA_MESSAGES, "flows": ["ingress"], "permission": "allow",
              "key_exprs": ["**"]}]
    subjects = [{"id": ROUTER, "cert_common_names": [ROUTER]}]
    policies = [{"id": ROUTER, "rules": ["other", "send", "relay"], "subjects": [ROUTER]}]
    for name, keys in owned_keys(namespace, domain_id).items():
        rules.append({"id": f"put-{name}", "messages": _DATA_MESSAGES, "flows": ["ingress"],
                      "permission": "allow", "key_exprs": keys})
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"id": name, "rules": ["other", "send", f"put-{name}"], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
