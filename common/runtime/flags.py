"""Command-line flags every process shares, and the scenario they select."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from zenav.common.errors import ZenavError
from zenav.common.protocol.ros2 import DEFAULT_DOMAIN_ID, DEFAULT_ROUTER, check_domain_id
from zenav.common.protocol.topics import DEFAULT_DRIVE, DEFAULT_NAMESPACE, DRIVE_MODES
from zenav.common.runtime.security import add_link_flags
from zenav.common.scenario.load import load
from zenav.common.scenario.params import Scenario


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr ("<prog>: error: ..."), exit 2:
    argparse's own prints its usage text first."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def parse_set(items: list[str]) -> dict[str, object]:
    """--set a.b=VALUE: VALUE parsed as TOML (1.5, true, "x", [1, 2]) else kept as a string."""
    import tomllib

    out: dict[str, object] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ZenavError(f"--set {item!r}: expected KEY=VALUE, e.g. ekf.q_xy_m2ps=1e-3")
        try:
            out[key] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = raw
    return out


def add_common_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="default", help="built-in name or path to a .toml")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario parameter, e.g. --set controller.cruise_speed_mps=0.5")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--drive-with", choices=DRIVE_MODES, default=DEFAULT_DRIVE,
                   help="the estimate the mapper maps with and the planner and controller drive by: "
                        "alone (blind, as the study drove) or with +map, moved into the map frame by "
                        "the mapper's scan matching (default %(default)s)")
    p.add_argument("--realtime", action="store_true", help="pace to the wall clock, nobody waits")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (default: an ephemeral loopback port)")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="robot namespace, the key prefix")
    add_link_flags(p)
    p.add_argument("--viewer", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="also stream the Rerun data live to a viewer: one started here (or already "
                        "on port 9876), or the one at ADDRESS, e.g. rerun+http://HOST:9876/proxy")
    p.add_argument("--domain-id", type=int, default=DEFAULT_DOMAIN_ID, metavar="N",
                   help="ROS_DOMAIN_ID of the run's keys (default %(default)s, ROS 2's)")
    p.add_argument("--ros2", nargs="?", const=DEFAULT_ROUTER, default=None, metavar="ENDPOINT",
                   help=f"also connect to an rmw_zenoh router, so ROS 2 nodes see the run "
                        f"(default endpoint {DEFAULT_ROUTER})")


def process_parser(name: str, doc: str) -> argparse.ArgumentParser:
    p = OneLineParser(prog=f"zenav process {name}", description=doc.split("\n")[0])
    add_common_flags(p)
    p.add_argument("--out", type=Path, default=None, help="run folder for this process's recording")
    p.add_argument("--recording-id", default="zenav", help="the run's shared Rerun recording id")
    p.add_argument("--no-record", action="store_true", help="write no MCAP/Rerun output")
    p.add_argument("--instance", type=int, default=0,
                   help="restart count: instance N > 0 records to <name>.N.mcap/.rrd")
    p.add_argument("--external", default="", metavar="NAME,...",
                   help="processes a ROS 2 node stands in for (the supervisor's --external): "
                        "their topics are taken whole, they put no zenav sub-streams")
    return p


def record_stem(name: str, instance: int) -> str:
    return name if instance == 0 else f"{name}.{instance}"


def scenario_from_flags(args: argparse.Namespace) -> Scenario:
    """The scenario named by --scenario with --set and --seed applied (ConfigError when wrong)."""
    check_domain_id(args.domain_id)
    overrides = parse_set(args.set)
    if args.seed is not None:
        overrides["seed"] = args.seed
    return load(args.scenario, overrides)
