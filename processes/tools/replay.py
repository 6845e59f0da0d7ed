"""replay (`zenav replay`, `zenav diff`): a recording is a regression test.

`zenav replay DIR [--process NAME ...] [--tolerance X] [--set KEY=VALUE ...]` starts the named
processes (default: everything downstream of the sim) as real OS processes over zenoh, on the
recorded scenario (DIR/scenario.json), and plays them the recorded messages of the topics they
subscribe to but do not produce, in lockstep: tick k's inputs go out (clock last), then replay waits
until every output the replayed processes owe at k has arrived, then goes on to k+1. The replayed
processes record into DIR/replay-<time>/ (or --out); afterwards every message they published is
compared with the recorded one, topic by topic and tick by tick: bytes first, then, where bytes
differ, the decoded fields (floats exact unless --tolerance). Prints the first divergence; exits 0
only when everything matches, 1 on a divergence or a stall, 2 on bad input.

`zenav diff A B`: two run folders' summaries and per-topic divergence side by side.

`zenav replay --refresh-golden [NAME ...]`: re-records the golden recordings (recordings/golden/)
from their recipes, prints how their summary figures moved, and replays each fresh one once.

Replay stands in for every process it does not start (it declares their health tokens), so the
replayed processes pass their mesh barrier as in a full run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

from zenav.common.protocol import messages
from zenav.common.runtime.bus import Bus, wait_until_matched
from zenav.common.protocol.clock import ns_to_tick
from zenav.common.protocol.codec import decode
from zenav.common.errors import CodecError, MessageRejected, ZenavError
from zenav.common.runtime.barrier import READY_PREFIX
from zenav.common.runtime.flags import OneLineParser, parse_set
from zenav.common.runtime.spawn import free_port, process_command, start, stop_all
from zenav.common.recording.compare import TopicReport, compare_topic, first_divergence, topic_hashes
from zenav.common.recording.reader import load_run, read_run
from zenav.common.recording.versions import version_drift
from zenav.common.scenario.load import load
from zenav.common.protocol.topics import (DEFAULT_DRIVE, DEFAULT_NAMESPACE, DRIVE_MODES, PROCESSES,
                                          SUPERVISOR, TOPICS, inputs_of, published_by, runs_at)

DOWNSTREAM = ("estimator", "mapper", "planner", "controller")
READY_TIMEOUT_S = 60.0
RESEND_EVERY_S = 0.5  # [s] wall: re-publish tick k's clock while its outputs are missing
STOP_GRACE_S = 10.0


def replay_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="zenav replay", description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path, nargs="?", help="a run folder (zenav run --out DIR)")
    p.add_argument("--process", action="append", choices=DOWNSTREAM, default=[],
                   help="a process to replay (repeatable; default: all downstream of the sim)")
    p.add_argument("--tolerance", type=float, default=0.0,
                   help="floats within this count as equal (default 0: exact)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter of the replayed processes, e.g. ekf.q_xy_m2ps=1e-2")
    p.add_argument("--drive-with", choices=DRIVE_MODES, default=None,
                   help="default: the recording's (summary.json)")
    p.add_argument("--out", type=Path, default=None, help="default: RUN/replay-<time>")
    p.add_argument("--last-tick", type=int, default=None,
                   help="stop after this tick (default: the end of the recording)")
    p.add_argument("--timeout-s", type=float, default=10.0,
                   help="[s] wall a tick's outputs may take before replay reports a stall")
    p.add_argument("--refresh-golden", nargs="*", metavar="NAME", default=None,
                   help="re-record the golden recordings (all, or the named ones) and show the diff")
    return p


def main(argv=None) -> int:
    args = replay_parser().parse_args(argv)
    if args.refresh_golden is not None:
        from zenav.processes.tools.golden import refresh_golden  # it replays through this main

        return refresh_golden(args.refresh_golden)
    if args.run is None:
        print("zenav replay: expected a run folder, e.g. zenav replay recordings/golden/default-5s",
              file=sys.stderr)
        return 2
    try:
        rec = load_run(args.run)
        drive_with = args.drive_with or _recorded_drive_with(args.run)
        toml = rec.scenario_toml()
        with tempfile.TemporaryDirectory() as tmp:  # check the --set before making a folder
            (Path(tmp) / "scenario.toml").write_text(toml)
            load(str(Path(tmp) / "scenario.toml"), parse_set(args.set))
        out = (args.out or args.run / f"replay-{datetime.now().strftime('%Y%m%d-%H%M%S')}").resolve()
        out.mkdir(parents=True, exist_ok=True)
        toml_path = out / "scenario.toml"
        toml_path.write_text(toml)
        scenario = load(str(toml_path), parse_set(args.set))
    except (ZenavError, OSError, json.JSONDecodeError) as exc:
        print(f"zenav replay: {exc}", file=sys.stderr)
        return 2
    from zenav.common.scenario.config import to_dict

    (out / "scenario.json").write_text(json.dumps(to_dict(scenario), indent=2))
    processes = args.process or list(DOWNSTREAM)
    print(f"replaying {', '.join(processes)} of {args.run} (driving with {drive_with}) into {out}")
    player = Player(rec, scenario, processes, drive_with, toml_path, args.set, out, args.timeout_s,
                    args.last_tick)
    t0 = time.monotonic()
    problem = player.run()
    wall = time.monotonic() - t0
    reports = compare_replay(rec, out, processes, player.last_tick, args.tolerance)
    ok = problem is None and all(r.ok for r in reports)
    result = {"ok": ok, "problem": problem, "last_tick": player.last_tick, "wall_s": wall,
              "resends": player.resends,
              "tolerance": args.tolerance, "set": args.set, "processes": processes,
              "topics": {r.topic: {"compared": r.compared, "identical": r.identical,
                                   "within_tolerance": r.within_tolerance, "missing": r.missing,
                                   "extra": r.extra, "first": r.first.line() if r.first else None}
                         for r in reports}}
    (out / "replay.json").write_text(json.dumps(result, indent=2))
    _print_reports(reports)
    waits = sorted(player.tick_wall_s) or [0.0]
    print(f"replayed ticks 0..{player.last_tick} in {wall:.1f} s wall; per tick median "
          f"{1e3 * waits[len(waits) // 2]:.1f} ms, max {1e3 * waits[-1]:.0f} ms; {player.resends} re-sends")
    if problem:
        print(f"REPLAY FAILED: {problem}")
    first = first_divergence(reports)
    if first is not None:
        print(f"FIRST DIVERGENCE: {first.line()}")
        drift = version_drift(_recorded_summary(args.run).get("versions"))
        if drift:
            print(drift)
    print("replay matches the recording" if ok else "replay differs from the recording")
    return 0 if ok else 1


def _recorded_summary(run: Path) -> dict:
    """The recording's summary.json ({} when it has none)."""
    summary = run / "summary.json"
    return json.loads(summary.read_text()) if summary.is_file() else {}


def _recorded_drive_with(run: Path) -> str:
    return _recorded_summary(run).get("drive_with", DEFAULT_DRIVE)


def _print_reports(reports: list[TopicReport]) -> None:
    print(f"{'topic':<26} {'compared':>8} {'identical':>9} {'within tol':>10} {'missing':>7} {'extra':>6}")
    for r in reports:
        print(f"{r.topic:<26} {r.compared:8d} {r.identical:9d} {r.within_tolerance:10d} "
              f"{r.missing:7d} {r.extra:6d}  {'ok' if r.ok else 'DIFFERS'}")


class Player:
    """Feeds recorded inputs to real processes tick by tick and waits for their outputs."""

    def __init__(self, rec, scenario, processes, drive_with, scenario_path, sets, out, timeout_s,
                 last_tick=None):
        self.rec, self.processes, self.drive_with = rec, list(processes), drive_with
        self.stop_after = last_tick
        self.scenario_path, self.sets, self.out, self.timeout_s = scenario_path, sets, out, timeout_s
        produced = {t.name for p in processes for t in published_by(p)}
        # a fitted 3D LiDAR adds `points` to the mapper's inputs
        lidar3d = {"points": True} if scenario.sensors.lidar3d is not None else {}
        self.inputs = {p: inputs_of(p, drive_with, **lidar3d) for p in processes}
        self.fed = sorted({i.topic for ins in self.inputs.values() for i in ins} - produced,
                          key=lambda n: (n == "clock", list(TOPICS).index(n)))  # clock last
        self.recorded = rec.topics()
        self.outputs = sorted(produced)
        self.last_tick = -1
        self._cv = threading.Condition()
        self._arrived: set[tuple[str, int]] = set()
        self.drops = 0
        self.resends = 0
        self.tick_wall_s: list[float] = []  # [s] wall from publishing tick k to its last output

    def _on_output(self, name: str):
        msgtype = TOPICS[name].msgtype

        def on_payload(raw: bytes) -> None:
            try:
                tick = ns_to_tick(messages.stamp_ns(decode(raw, msgtype)))
            except (CodecError, MessageRejected, AttributeError):
                self.drops += 1
                return
            with self._cv:
                self._arrived.add((name, tick))
                self._cv.notify_all()

        return on_payload

    def _final_tick(self) -> int:
        """The last tick whose fed inputs are all in the recording (ticks run from 0 without gaps)."""
        last = max((max(self.recorded.get(n, {0: None})) for n in self.fed), default=-1)
        for k in range(last + 1):
            for p in self.processes:
                if not runs_at(p, k):
                    continue
                for i in self.inputs[p]:
                    if i.topic not in self.fed or i.latched:
                        continue
                    if TOPICS[i.topic].due(k - i.lag) and (k - i.lag) not in self.recorded.get(i.topic, {}):
                        return k - 1
        return last

    def run(self) -> str | None:
        """None when every tick went through, else a one-line reason."""
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        bus = Bus.open(listen=[endpoint], namespace=self.rec.namespace or DEFAULT_NAMESPACE)
        procs: dict[str, subprocess.Popen] = {}
        try:
            for name in [*PROCESSES, SUPERVISOR]:
                if name not in self.processes:
                    bus.declare_alive(name)
            for name in self.outputs:
                if TOPICS[name].period_ticks is not None:
                    bus.subscribe(name, self._on_output(name))
            pubs = {n: bus.publisher(n) for n in self.fed}
            ready: set[str] = set()
            bus.watch_alive(lambda n, alive: (ready.add if alive else ready.discard)(n), READY_PREFIX)
            for name in self.processes:
                procs[name] = self._spawn(name, endpoint)
            deadline = time.monotonic() + READY_TIMEOUT_S
            while not set(self.processes) <= ready:
                dead = [n for n, p in procs.items() if p.poll() is not None]
                if dead:
                    return f"{dead[0]} exited during start-up (see {self.out / (dead[0] + '.log')})"
                if time.monotonic() > deadline:
                    return f"not ready after {READY_TIMEOUT_S:.0f} s: {sorted(set(self.processes) - ready)}"
                time.sleep(0.01)
            if not wait_until_matched(list(pubs.values()), 10.0):
                return "the replayed processes never subscribed to the fed topics"
            return self._feed(pubs, procs)
        finally:
            stop_all(procs, STOP_GRACE_S)
            bus.close()

    def _spawn(self, name: str, endpoint: str) -> subprocess.Popen:
        cmd = process_command(name, str(self.scenario_path), endpoint, self.drive_with, str(self.out),
                              f"replay-{os.getpid()}", self.rec.namespace or DEFAULT_NAMESPACE,
                              self.sets)
        with open(self.out / f"{name}.log", "w") as logf:  # the child keeps its copy
            return start(cmd, logf)

    def _feed(self, pubs, procs) -> str | None:
        final = self._final_tick()
        if self.stop_after is not None:
            final = min(final, self.stop_after)
        for name in self.fed:  # latched inputs (goal_pose) go out once, before tick 0
            if TOPICS[name].period_ticks is None:
                for k in sorted(self.recorded.get(name, {})):
                    for raw in self.recorded[name][k]:
                        pubs[name].put(raw)
        for k in range(final + 1):
            sent = []
            for name in self.fed:
                if TOPICS[name].period_ticks is None:
                    continue
                for raw in self.recorded.get(name, {}).get(k, []):
                    pubs[name].put(raw)
                    sent.append((name, raw))
            owed = {(t.name, k) for p in self.processes if runs_at(p, k) for t in published_by(p)
                    if t.due(k)}
            t0 = time.monotonic()
            deadline = t0 + self.timeout_s
            with self._cv:
                while not owed <= self._arrived:
                    if self._cv.wait(RESEND_EVERY_S):
                        continue
                    dead = [n for n, p in procs.items() if p.poll() is not None]
                    if dead:
                        return f"{dead[0]} exited at tick {k} (see {self.out / (dead[0] + '.log')})"
                    if time.monotonic() > deadline:
                        missing = sorted(n for n, _ in owed - self._arrived)
                        return f"stalled at tick {k}: no {', '.join(missing)} within {self.timeout_s:g} s"
                    self.resends += 1
                    for name, raw in sent:  # someone lost a message: the tick protocol's re-send
                        if name == "clock":
                            pubs[name].put(raw)
                self._arrived = {a for a in self._arrived if a[1] >= k}
            self.tick_wall_s.append(time.monotonic() - t0)
            self.last_tick = k
        return None


def compare_replay(rec, out: Path, processes, last_tick: int, tol: float) -> list[TopicReport]:
    """Every topic the replayed processes recorded, against what they recorded in the original run,
    up to the last tick replayed and the last tick the original recorded on that topic."""
    replayed = read_run(out, processes)  # empty when none of them recorded anything
    reports = []
    for p in processes:
        for name, ticks in sorted(rec.by_process.get(p, {}).items()):
            mine = replayed.ticks(p, name)
            horizon = min(last_tick, max(ticks) if ticks else -1)
            reports.append(compare_topic(name, rec.msgtypes[name], ticks, mine, tol, horizon))
    return reports


# ---- zenav diff ---------------------------------------------------------------------------------
def _flatten(d, prefix="") -> dict[str, object]:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        elif isinstance(v, (int, float, str, bool)) or v is None:
            out[key] = v
    return out


def summary_table(a: dict, b: dict, a_name: str = "A", b_name: str = "B") -> list[str]:
    """Side-by-side summary figures (numbers and strings; per-process stats left out)."""
    fa = _flatten({k: v for k, v in a.items() if k not in ("process_stats", "events")})
    fb = _flatten({k: v for k, v in b.items() if k not in ("process_stats", "events")})
    lines = [f"{'figure':<40} {a_name:>14} {b_name:>14} {'B - A':>12}"]
    for key in sorted(set(fa) | set(fb), key=lambda k: list({**fa, **fb}).index(k)):
        va, vb = fa.get(key), fb.get(key)
        delta = ""
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and not isinstance(va, bool):
            delta = f"{vb - va:+12.4g}" if va != vb else f"{'=':>12}"
        elif va == vb:
            delta = f"{'=':>12}"
        lines.append(f"{key:<40} {_fmt(va):>14} {_fmt(vb):>14} {delta:>12}")
    return lines


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return "-" if v is None else str(v)


def diff_runs(a_dir: Path, b_dir: Path, tol: float = 0.0) -> tuple[list[str], list[TopicReport], int]:
    """Per-topic divergence of two run folders over the ticks both recorded (clock)."""
    a, b = load_run(a_dir), load_run(b_dir)
    ta, tb = a.topics(), b.topics()
    last = min(max(ta.get("clock") or [-1]), max(tb.get("clock") or [-1]))  # the last clock of each
    if last < 0:  # no sim in one of them (a replay folder): the ticks both have
        last = min(max((max(t) for t in ta.values() if t), default=-1),
                   max((max(t) for t in tb.values() if t), default=-1))
    lines = [f"{'topic':<26} {'A msgs':>7} {'B msgs':>7} {'same':>6}  {'hash A':<12} {'hash B':<12} "
             "first divergence"]
    reports = []
    for name in sorted(set(ta) & set(tb)):
        ca = {k: v for k, v in ta[name].items() if k <= last}
        cb = {k: v for k, v in tb[name].items() if k <= last}
        r = compare_topic(name, a.msgtypes[name], ca, cb, tol, last)
        reports.append(r)
        lines.append(f"{name:<26} {sum(map(len, ca.values())):7d} {sum(map(len, cb.values())):7d} "
                     f"{r.identical + r.within_tolerance:6d}  {topic_hashes(ca)[:12]:<12} "
                     f"{topic_hashes(cb)[:12]:<12} {r.first.line('A', 'B') if r.first else '-'}")
    for name in sorted(set(ta) ^ set(tb)):
        lines.append(f"{name:<26} only in {'A' if name in ta else 'B'}")
    return lines, reports, last


def diff_main(argv=None) -> int:
    p = OneLineParser(prog="zenav diff", description="Two runs side by side.")
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--tolerance", type=float, default=0.0)
    args = p.parse_args(argv)
    try:
        lines, reports, last = diff_runs(args.a, args.b, args.tolerance)
        sa, sb = (json.loads((d / "summary.json").read_text()) if (d / "summary.json").is_file() else {}
                  for d in (args.a, args.b))
    except (ZenavError, OSError, json.JSONDecodeError) as exc:
        print(f"zenav diff: {exc}", file=sys.stderr)
        return 2
    print(f"A = {args.a}\nB = {args.b}")
    if sa or sb:
        print("\n".join(summary_table(sa, sb)))
    print(f"\nper topic, ticks 0..{last} (the ticks both runs recorded):")
    print("\n".join(lines))
    first = first_divergence(reports)
    print(f"FIRST DIVERGENCE: {first.line('A', 'B')}" if first else "every common topic is identical")
    return 0 if first is None else 1


if __name__ == "__main__":
    raise SystemExit(main())
