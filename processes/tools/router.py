"""`zenav router`: a zenoh router (a zenoh-python session in router mode) for runs across networks.

Processes started with `--client --connect <this endpoint>` reach each other only through it: a
host that cannot reach another directly (another subnet, a NAT) still joins the run. With
`--tls-cert/--tls-key/--tls-ca` it speaks TLS with mutual authentication and enforces the run's
access control (common/runtime/security.py), its own certificate's common name being `router`.
Runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import sys

from zenav.common.errors import ZenavError
from zenav.common.protocol.ros2 import DEFAULT_DOMAIN_ID, check_domain_id
from zenav.common.protocol.topics import DEFAULT_NAMESPACE
from zenav.common.runtime.bus import Bus
from zenav.common.runtime.flags import OneLineParser
from zenav.common.runtime.security import ROUTER, Link, add_tls_flags, tls_files
from zenav.common.runtime.signals import stop_on_signals

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def router_parser() -> OneLineParser:
    p = OneLineParser(prog="zenav router", description="A zenoh router for runs across networks.")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint to listen on (default {DEFAULT_LISTEN}; tls/ when --tls-* is given)")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="the runs' robot namespace (access control)")
    p.add_argument("--domain-id", type=int, default=DEFAULT_DOMAIN_ID, metavar="N",
                   help="the runs' ROS_DOMAIN_ID (access control)")
    add_tls_flags(p)
    return p


def main(argv=None) -> int:
    """0 after SIGINT/SIGTERM; 2 with one line on stderr on bad flags, files or a taken port."""
    args = router_parser().parse_args(argv)
    listen = args.listen or [DEFAULT_LISTEN]
    try:
        check_domain_id(args.domain_id)
        link = Link(tls_files(args.tls_cert, args.tls_key, args.tls_ca, ROUTER), "router", args.namespace,
                    args.domain_id)
        bus = Bus.open(listen=listen, namespace=args.namespace, link=link, one_runtime=False)
    except ZenavError as exc:
        print(f"zenav router: {exc}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    print(f"zenav router: listening on {', '.join(link.endpoints(listen))}"
          f"{' (TLS, access control)' if link.tls else ''}", file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        bus.close()
    return 0
