"""`zenav COMMAND [flags]`: the one command line of the project.

Each command lives in its own module, imported only when it is used, so that `zenav scenarios`
loads neither the bus nor the viewer.
"""

from __future__ import annotations

import importlib
import sys

from zenav.common.protocol.topics import PROCESSES

USAGE = """usage: zenav COMMAND [flags]
  run        run a scenario end to end and record it (zenav run --help)
  scenarios  list the built-in scenarios
  map        a run's final map as a map_server YAML + PGM: zenav map save RUN_DIR OUT.yaml
  process    run one process of the pipeline: zenav process NAME --connect tcp/HOST:PORT
  compare    the study's comparison of the three estimators, as a report
  sweep      many runs over scenarios, seeds, modes, grids and start/goal pairs, here or on Ray
  replay     feed a recording to the processes again and compare what they publish
  diff       two runs' summaries and per-topic divergence side by side
  bench      the benchmark: real-time factor, latencies, per-operation costs
  router     a zenoh router for runs across networks (zenav router --listen tcp/0.0.0.0:7447)"""

# name -> "module:function(argv)"
COMMANDS = {"run": "zenav.processes.supervisor.shell:main",
            "scenarios": "zenav.processes.cli:scenarios_command",
            "map": "zenav.processes.cli:map_command",
            "process": "zenav.processes.cli:process_command",
            "compare": "zenav.processes.tools.compare:main",
            "sweep": "zenav.processes.tools.sweep.cli:main",
            "replay": "zenav.processes.tools.replay:main",
            "diff": "zenav.processes.tools.replay:diff_main",
            "bench": "zenav.processes.tools.bench:main",
            "router": "zenav.processes.tools.router:main"}


def main(argv=None) -> int:
    """0 on success; 2 on no command, an unknown one, or bad flags (one line on stderr)."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        print(f"zenav: unknown command {command!r}\n{USAGE}", file=sys.stderr)
        return 2
    module, function = COMMANDS[command].split(":")
    code = getattr(importlib.import_module(module), function)(rest)
    sinks = sys.modules.get("zenav.common.recording.sinks")
    if sinks is not None and sinks.FAILED:  # rerun's exit hook would wait on that writer forever
        from zenav.common.runtime.loop import exit_process

        exit_process(code)
    return code


def scenarios_command(argv=None) -> int:
    """`zenav scenarios`: the built-ins, a line each; `--export-grid NAME OUT.npy|OUT.pgm` writes a
    scenario's ground-truth grid (common/scenario/world.py export_grid)."""
    from zenav.common.errors import ConfigError
    from zenav.common.runtime.flags import OneLineParser
    from zenav.common.scenario.load import builtin_names, load

    p = OneLineParser(prog="zenav scenarios", description="List the built-in scenarios.")
    p.add_argument("--export-grid", nargs=2, metavar=("SCENARIO", "OUT"),
                   help="write the ground-truth occupancy grid (.npy bool, or .pgm image)")
    p.add_argument("--resolution", type=float, default=0.05, help="[m] cell size of the exported grid")
    args = p.parse_args(argv)
    if args.export_grid:
        from zenav.common.scenario.world import export_grid

        try:
            grid = export_grid(load(args.export_grid[0]), args.export_grid[1], args.resolution)
        except (ConfigError, OSError) as exc:
            print(f"zenav scenarios: {exc}", file=sys.stderr)
            return 2
        print(f"{args.export_grid[1]}: {grid.shape[1]} x {grid.shape[0]} cells of {args.resolution} m, "
              f"{int(grid.sum())} occupied")
        return 0
    for name in builtin_names():
        try:
            s = load(name)
            print(f"{name:<14} {s.description}")
        except ConfigError as exc:
            print(f"{name:<14} INVALID: {exc}")
    return 0


def process_command(argv) -> int:
    """`zenav process NAME [flags]`: one process of the pipeline, e.g. on another host."""
    if not argv or argv[0] not in PROCESSES:
        print(f"zenav process: expected one of {', '.join(PROCESSES)}", file=sys.stderr)
        return 2
    return importlib.import_module(f"zenav.processes.{argv[0]}.shell").main(argv[1:])


def map_command(argv) -> int:
    """`zenav map save RUN_DIR OUT.yaml`: the mapper's last map of a run as a map_server YAML and
    PGM (common/mapfile.py), for `zenav run --map` or Nav2's map_server. 0 when written, 2 with one
    line when the run folder holds no map or OUT cannot be written."""
    from pathlib import Path

    from zenav.common.errors import ConfigError
    from zenav.common.mapfile import save_map
    from zenav.common.protocol.topics import DEFAULT_NAMESPACE
    from zenav.common.runtime.flags import OneLineParser

    p = OneLineParser(prog="zenav map", description="Prior maps in the ROS map_server format.")
    sub = p.add_subparsers(dest="action", required=True, metavar="save")
    save = sub.add_parser("save", help="the final map of a run folder as OUT.yaml and OUT.pgm")
    save.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    save.add_argument("out", type=Path, metavar="OUT.yaml")
    save.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="the robot's namespace in the run")
    args = p.parse_args(argv)
    if args.out.suffix != ".yaml":
        print(f"zenav map save: {args.out}: expected a .yaml path (the .pgm is written beside it)",
              file=sys.stderr)
        return 2
    try:
        tick, grid, occ = last_map(args.run_dir, args.namespace)
        pgm = save_map(args.out, occ, grid)
    except ConfigError as exc:
        print(f"zenav map save: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"zenav map save: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"{args.out} + {pgm.name}: the map of tick {tick}, {grid.width} x {grid.height} cells of "
          f"{grid.resolution_m:.4g} m, {int((occ == 100).sum())} occupied, {int((occ == 0).sum())} free")
    return 0


def last_map(run_dir, namespace: str):
    """(tick, GridSpec, int8 (H, W)) of the last map the mapper of a run folder published (its last
    instance's); ConfigError when there is none."""
    from zenav.common.errors import CodecError, ConfigError, MessageRejected
    from zenav.common.grid import GridSpec
    from zenav.common.protocol import messages
    from zenav.common.protocol.clock import ns_to_tick
    from zenav.common.protocol.codec import decode
    from zenav.common.recording.reader import instance_files, read_mcap

    if not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: not a folder; expected a run folder (zenav run --out DIR)")
    from mcap.exceptions import McapError

    last = None
    try:
        for path in instance_files(run_dir, "mapper"):
            for _, msgtype, log_ns, raw in read_mcap(path, [f"/{namespace}/map"]):
                last = msgtype, log_ns, raw
    except McapError as exc:
        raise ConfigError(f"{run_dir}: unreadable mapper MCAP: {exc}") from None
    if last is None:
        raise ConfigError(f"{run_dir}: no map in mapper.mcap (namespace {namespace!r}); expected a "
                          "recorded zenav run folder")
    try:
        msg = decode(last[2], last[0])
        return ns_to_tick(last[1]), GridSpec.of_message(msg), messages.grid_array(msg)
    except (CodecError, MessageRejected) as exc:
        raise ConfigError(f"{run_dir}: the last map does not decode: {exc}") from None
