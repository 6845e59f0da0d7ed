"""`zenav bench`'s command line and the order of its measurements."""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from zenav.common.runtime.flags import OneLineParser
from zenav.processes.tools.bench import cores
from zenav.processes.tools.bench.deliveries import deliveries_block
from zenav.processes.tools.bench.hops import HOP_NAMESPACES, EchoPeer, echo_main
from zenav.processes.tools.bench.pipeline import pipeline_block, realtime_soak, run_pipeline
from zenav.processes.tools.bench.report import machine, table, targets
from zenav.processes.tools.bench.stats import get, repeated, safe
from zenav.processes.tools.bench.work import process_work_ms, work_block


def _op_costs(quick: bool, reps: int) -> dict:
    """The cores' per-operation measurements, each a zero-argument call giving its spreads."""
    n_small = 300 if quick else 2000
    return {
        "ekf_step_us": lambda: repeated(lambda: cores.ekf_step_us(n_small), reps),
        "controller_step_us": lambda: repeated(lambda: cores.controller_step_us(n_small), reps),
        "inflation_ms": lambda: repeated(lambda: cores.inflation_ms(5 if quick else 20), reps),
        "mapper_default_ms": lambda: repeated(lambda: cores.mapper_default_ms(5 if quick else 10), reps),
        # the 200 m map is 16 M cells: two repeats of 10 scans per size keep the bench inside 5 minutes
        "mapper_growth_ms": lambda: repeated(lambda: cores.mapper_growth_ms(scans=3 if quick else 10), min(reps, 2)),
        # 20 plans are the samples; repeating them costs seconds per repeat
        "ompl_solve_ms": lambda: repeated(lambda: cores.ompl_solve_ms(5 if quick else 20), 1),
        "codec_us": lambda: repeated(lambda: cores.codec_us(100 if quick else 500), reps),
    }


def _two_processes(res: dict, quick: bool, reps: int, step) -> None:
    """The sim alone (compute only, and lockstep over the bus) and the hop latencies, into res."""
    step("sim alone")
    res["sim_alone"] = {"compute_only": safe(lambda: repeated(lambda: cores.sim_compute_rtf(120 if quick else 600), reps))}
    peer = EchoPeer()
    try:
        res["sim_alone"]["bus_lockstep"] = safe(lambda: repeated(lambda: peer.sim_ceiling(300 if quick else 1200), reps))
        step("zenoh hops")
        res["hop_latency"] = {k: safe(lambda k=k: repeated(lambda: peer.hop(k, 200 if quick else 1000), reps))
                              for k in HOP_NAMESPACES}
    finally:
        peer.close()


def _pipelines(res: dict, args, work: Path, extra: list[str], step) -> None:
    """Pipeline runs recording and not, each repeated, the first recorded one's own work, and the
    share of the sim-alone ceiling, into res."""
    pipe_reps = 1 if args.quick else args.pipeline_repeats
    res["pipeline"] = {}
    for record in (True, False):
        label = "record" if record else "no_record"
        runs = []
        for i in range(pipe_reps):
            step(f"pipeline {label} {i + 1}/{pipe_reps}")
            hook = process_work_ms if record and i == 0 else None
            runs.append(run_pipeline(work, record, extra, on_recording=hook))
        res["pipeline"][label] = pipeline_block(runs)
    res["work"] = work_block(res)
    res["deliveries"] = deliveries_block(res["pipeline"]["record"]["runs"], res["work"])
    rtf = res["pipeline"]["record"]["steady_rtf"]["median"]
    ceiling = get(res, "sim_alone", "bus_lockstep", "rtf", "median")
    res["pipeline"]["share_of_ceiling"] = rtf / ceiling if rtf and ceiling else None


def run_bench(args) -> dict:
    """Every measurement the flags ask for, in order: the cores, the sim alone and the hops, the
    pipeline, then the py-spy profile and the realtime soak."""
    quick = args.quick
    reps = 1 if quick else args.repeats
    work = Path(tempfile.mkdtemp(prefix="zenav-bench-"))
    res: dict = {"machine": machine(), "quick": quick, "repeats": reps}
    t0 = time.monotonic()
    step = _progress(t0)
    res["ops"] = {"mapper_method": cores.MAPPER_METHOD}
    for name, fn in _op_costs(quick, reps).items():
        step(name)
        res["ops"][name] = safe(fn)
    _two_processes(res, quick, reps, step)
    limit = min(args.time_limit_s, 10.0) if quick and args.time_limit_s else args.time_limit_s
    extra = ["--set", f"time_limit_s={limit}"] if limit else []
    _pipelines(res, args, work, extra, step)
    if args.profile and not quick:
        step(f"py-spy profile ({args.profile_s:.0f} s)")
        prof = run_pipeline(work, True, extra, py_spy=args.py_spy, profile_s=args.profile_s,
                            keep_profiles=args.out.with_suffix(".pyspy"))
        res["profile"] = {"run": {k: v for k, v in prof.items() if k != "profile"}, "by_process": prof.get("profile", {})}
    if args.realtime_soak and not quick:
        step(f"realtime soak {args.realtime_soak:.0f} s")
        res["realtime_soak"] = realtime_soak(work, args.realtime_soak)
    res["targets"] = targets(res)
    res["bench_wall_s"] = time.monotonic() - t0
    shutil.rmtree(work, ignore_errors=True)
    return res


def _progress(t0: float):
    def step(what: str) -> None:
        print(f"[{time.monotonic() - t0:6.1f} s] {what}", file=sys.stderr, flush=True)
    return step


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="zenav bench", description="Benchmark the pipeline on this machine.")
    p.add_argument("--out", type=Path, default=Path("bench.json"), help="JSON output (default bench.json)")
    p.add_argument("--quick", action="store_true", help="fewer samples, one pipeline run each, no soak")
    p.add_argument("--repeats", type=int, default=3, help="repeats of the cheap measurements (default 3)")
    p.add_argument("--pipeline-repeats", type=int, default=3, help="pipeline runs per mode (default 3)")
    p.add_argument("--time-limit-s", type=float, default=20.0,
                   help="sim seconds each pipeline run lasts at most (default 20; --quick 10; 0: to the goal)")
    p.add_argument("--realtime-soak", type=float, default=0.0, metavar="SECONDS",
                   help="also run --realtime this long and count late ticks (default off)")
    p.add_argument("--profile", action="store_true",
                   help="one more recorded run, each process sampled by py-spy while ticking (about 1 min more)")
    p.add_argument("--py-spy", default=shutil.which("py-spy"), metavar="PATH",
                   help="the py-spy executable for --profile (default: from PATH)")
    p.add_argument("--profile-s", type=float, default=15.0, help="py-spy duration once ticking (default 15)")
    p.add_argument("--echo", default=None, help=argparse.SUPPRESS)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    if args.echo:
        return echo_main(args.echo)
    if args.repeats < 1 or args.pipeline_repeats < 1:
        print("zenav bench: --repeats and --pipeline-repeats must be >= 1", file=sys.stderr)
        return 2
    if args.profile and not (args.py_spy and Path(args.py_spy).exists()):
        print(f"zenav bench: --profile needs py-spy (pip install py-spy, or --py-spy PATH); got {args.py_spy}",
              file=sys.stderr)
        return 2
    res = run_bench(args)
    args.out.write_text(json.dumps(res, indent=2, default=_jsonable))
    print(table(res))
    print(f"wrote {args.out}")
    return 0


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    raise TypeError(f"not JSON serialisable: {type(v)}")
