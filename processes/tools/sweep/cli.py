"""`zenav sweep`: runs over scenarios x seeds x drive modes x parameter grids x start/goal pairs,
each an ordinary `zenav run` folder under OUT/runs/<run id>, then OUT/sweep.json, OUT/report.md and
OUT/report.html.

    zenav sweep [--scenario NAME|FILE ...] [--seeds 1-20] [--modes ekf,ekf+map] [--grid KEY=V1,V2 ...]
                [--pairs N [--pairs-seed S]] [--set KEY=VALUE ...] [--map [SCENARIO=]MAP.yaml ...]
                [--file SWEEP.toml] [--out DIR]
                [--jobs N | --ray auto|ADDRESS [--summaries-only] [--max-retries N]]
                [--baseline OLD/sweep.json [--tolerance FIGURE=X ...]]

A run whose folder already holds a complete summary.json is not run again, so an interrupted sweep
started again carries on. Exit 0 when every run finished and the gate (if any) passed; 1 when a run
did not finish or a gated figure got worse (each named on stderr); 2 on bad input (one line).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from zenav.processes.tools.sweep import aggregate, gate, plan
from zenav.processes.tools.sweep.axes import (
    Axes,
    SweepError,
    parse_grid,
    parse_maps,
    parse_range,
    read_sweep_file,
)
from zenav.processes.tools.sweep.report import tables_md, write_report

DEFAULT_RUN_TIMEOUT_S = 1800.0  # [s] wall: far past the longest built-in's time limit in lockstep


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise SweepError(message)


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="zenav sweep", description=__doc__.split("\n")[0])
    p.add_argument("--scenario", action="append", default=None, metavar="NAME|FILE",
                   help="built-in name or .toml; repeat or comma-separate for several (default: default)")
    p.add_argument("--seeds", default=None, help="e.g. 1-20 or 1,4,7-9 (default: each scenario's own)")
    p.add_argument("--modes", default=None, help="comma-separated --drive-with modes (default: ekf+map)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2", help="a parameter axis")
    p.add_argument("--pairs", type=int, default=None, help="N random start/goal pairs per scenario")
    p.add_argument("--pairs-seed", type=int, default=None, help="the pairs' generator seed (default 6)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to every run")
    p.add_argument("--map", action="append", default=[], metavar="[SCENARIO=]MAP.yaml",
                   help="every run (of SCENARIO) localises against this prior map, mapping off")
    p.add_argument("--file", type=Path, default=None, help="a TOML sweep file with the axes")
    p.add_argument("--out", type=Path, default=None, help="sweep folder (default recordings/sweep)")
    p.add_argument("--jobs", type=int, default=None, help="runs at once here (default: cores / 2)")
    p.add_argument("--ray", default=None, metavar="auto|ADDRESS", help="run each run as a Ray task")
    p.add_argument("--summaries-only", action="store_true", help="with --ray: bring back only summaries")
    p.add_argument("--max-retries", type=int, default=2, help="with --ray: retries of a run whose worker died")
    p.add_argument("--run-timeout-s", type=float, default=DEFAULT_RUN_TIMEOUT_S, help="[s] wall per run")
    p.add_argument("--baseline", type=Path, default=None, help="an earlier sweep.json to gate against")
    p.add_argument("--tolerance", action="append", default=[], metavar="FIGURE=X",
                   help=f"allowed worsening, absolute; figures: {', '.join(gate.GATE_FIGURES)}")
    return p


def axes_from(args) -> Axes:
    """The flags over the sweep file over the defaults."""
    f = read_sweep_file(args.file) if args.file else {}
    scenarios = ([s for item in args.scenario for s in item.split(",") if s] if args.scenario
                 else list(f.get("scenarios", ("default",))))
    scenarios = [str(Path(s).resolve()) if s.endswith(".toml") else s for s in scenarios]
    grid = dict(f.get("grid", ()))
    grid.update(parse_grid(g) for g in args.grid)
    pairs = args.pairs if args.pairs is not None else f.get("pairs", 0)
    if pairs < 0 or (args.jobs is not None and args.jobs < 1) or args.max_retries < 0:
        raise SweepError("--pairs, --jobs and --max-retries take whole numbers (>= 0, --jobs >= 1)")
    return Axes(scenarios=tuple(scenarios),
                seeds=parse_range(args.seeds) if args.seeds else f.get("seeds", (None,)),
                modes=tuple(m for m in args.modes.split(",") if m) if args.modes else f.get("modes", ("ekf+map",)),
                grid=tuple(grid.items()), pairs=pairs,
                pairs_seed=args.pairs_seed if args.pairs_seed is not None else f.get("pairs_seed", 6),
                margin_m=f.get("margin_m", 0.3), sets=(*f.get("set", ()), *args.set),
                maps=parse_maps(args.map))


class Progress:
    """runs done / total, failures so far and an ETA from the runs made in this session, on stderr."""

    def __init__(self, total: int, done: int):
        self.total, self.done, self.failed, self.new = total, done, 0, 0
        self.t0 = time.monotonic()
        self.tty = sys.stderr.isatty()

    def update(self, ok: bool) -> None:
        self.done, self.new, self.failed = self.done + 1, self.new + 1, self.failed + (not ok)
        self.show()

    def show(self) -> None:
        left = self.total - self.done
        eta = "-" if not self.new else f"{(time.monotonic() - self.t0) / self.new * left / 60:.1f} min"
        line = f"sweep: {self.done}/{self.total} runs done, {self.failed} failed, ETA {eta}"
        print(("\r" + line) if self.tty else line, end="" if self.tty and left else "\n",
              file=sys.stderr, flush=True)


def record(run: plan.Run, run_dir: Path, result: dict, status: str) -> dict:
    summary = plan.read_complete(run_dir)
    rec = {**run.describe(), **result, "status": status if summary else "failed"}
    if result.get("cpu_s") and result.get("wall_s"):
        rec["cores_busy"] = round(result["cpu_s"] / result["wall_s"], 2)  # CPU s per wall s
    rec["figures"] = aggregate.figures_of(summary) if summary else None
    return rec


def main(argv=None) -> int:
    try:
        args = parser().parse_args(argv)
        axes = axes_from(args)
        runs = plan.build(axes)
        tolerances = gate.parse_tolerances(args.tolerance)
        baseline = gate.read_baseline(args.baseline) if args.baseline else None
        if args.ray:
            from zenav.processes.tools.sweep.ray_exec import RayExecutor

            executor = RayExecutor(args.ray, args.summaries_only, args.max_retries)
        else:
            from zenav.processes.tools.sweep.local import LocalExecutor

            executor = LocalExecutor(args.jobs)
    except SweepError as exc:
        print(f"zenav sweep: {exc}", file=sys.stderr)
        return 2
    out = (args.out or Path("recordings") / "sweep").resolve()
    result = sweep(runs, axes, out, executor, args.run_timeout_s)
    for line in tables_md(result):
        print(line)
    print(f"sweep: {out / 'sweep.json'}, report.md, report.html")
    failures = gate.compare(baseline, result["cells"], tolerances) if baseline is not None else []
    for line in failures:
        print(f"zenav sweep: gate: {line}", file=sys.stderr)
    if result["failed_runs"]:
        print(f"zenav sweep: {result['failed_runs']} runs did not finish", file=sys.stderr)
    return 1 if failures or result["failed_runs"] else 0


def sweep(runs: list[plan.Run], axes: Axes, out: Path, executor, timeout_s: float) -> dict:
    """Make the runs not already complete, then write and return sweep.json's content."""
    root = out / "runs"
    root.mkdir(parents=True, exist_ok=True)
    old = _old_records(out)
    records = {r.run_id: record(r, root / r.run_id, {**old.get(r.run_id, {}), "skipped": True}, "skipped")
               for r in runs if plan.read_complete(root / r.run_id)}
    todo = [r for r in runs if r.run_id not in records]
    progress = Progress(len(runs), len(records))
    progress.show()
    t0 = time.monotonic()

    def on_done(run, result):
        records[run.run_id] = rec = record(run, root / run.run_id, result, "done")
        progress.update(rec["status"] == "done")

    try:
        executor.run_all(todo, root, axes.sets, str(os.getpid()), timeout_s, on_done)
    finally:
        ordered = [records[r.run_id] for r in runs if r.run_id in records]
        result = {"axes": {"scenarios": axes.scenarios, "seeds": axes.seeds, "modes": axes.modes,
                           "grid": dict(axes.grid), "pairs": axes.pairs, "pairs_seed": axes.pairs_seed,
                           "set": axes.sets, "maps": dict(axes.maps)},
                  "executor": executor.describe(), "total_runs": len(runs),
                  "skipped_runs": sum(r["status"] == "skipped" for r in ordered),
                  "failed_runs": len(runs) - sum(r["status"] != "failed" for r in ordered),
                  "retried_runs": [r["run_id"] for r in ordered if r.get("retried")],
                  "wall_s": round(time.monotonic() - t0, 1),
                  "figures": {k: {"summary_key": ".".join(p), "better": b, "what": d}
                              for k, (p, b, d) in aggregate.FIGURES.items()},
                  "cells": aggregate.cells(ordered), "runs": ordered}
        (out / "sweep.json").write_text(json.dumps(result, indent=1))
        write_report(result, out)
    return result


def _old_records(out: Path) -> dict:
    """The previous sweep.json's records by run id (wall, CPU, attempts of the runs skipped now)."""
    try:
        runs = json.loads((out / "sweep.json").read_text())["runs"]
    except (OSError, ValueError, KeyError):
        return {}
    keep = ("rc", "wall_s", "cpu_s", "attempts", "retried", "node")
    return {r["run_id"]: {k: r[k] for k in keep if k in r} for r in runs}
