"""Each process's own work, without the bus: a recorded run's inputs fed to each downstream
process's shell through its real inbox callbacks, and the sim's own loop on the run's recorded
commands, one process at a time on this thread, against the CPU the pipeline spent per sim tick."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from zenav.common.protocol.clock import CLOCK_HZ, DT_S, tick_to_ns
from zenav.common.protocol.codec import encode
from zenav.common.protocol.topics import TOPICS
from zenav.processes.tools.bench.stats import cpu_clock, get, safe

WORK_PROCESSES = ("estimator", "mapper", "planner", "controller")
SIM_WORK_PARTS = ("sense", "messages", "rerun", "inputs", "step")  # _sim_work's figures, in loop order


def process_work_ms(run: Path) -> dict:
    """CPU ms per sim tick of each downstream process's own work on a recorded run, one process
    at a time on this thread, no bus: the recorded inputs through the process's real inbox
    callbacks (decode, checks, re-stamped repeats), its shell's on_tick (Rerun logging included)
    and the encoding and MCAP writing of its outputs. Set against the pipeline's CPU per sim tick,
    the rest is what running as six processes on a shared machine costs (zenoh, wake-ups, the
    scheduler), not the robotics."""
    from zenav.common.recording.reader import load_run

    rec = load_run(run)
    topics = rec.topics()
    last = max(max(v) for v in topics.values())
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "scenario.toml").write_text(rec.scenario_toml())
        for name in WORK_PROCESSES:
            out[name] = _one_process_work(name, tmp, topics, last)
        out["sim"] = safe(lambda: _sim_work(tmp, topics, last))  # the others' figures stand without it
    out["ticks"] = last + 1
    return out


def _open_shell(name: str, tmp: Path):
    """Process `name`'s shell on tmp/scenario.toml with its sinks in tmp, its inbox, and the inbox
    callbacks in feeding order (clock last): (shell, inbox, feed, rerun, mcap)."""
    import importlib
    import logging

    from zenav.common.protocol.topics import inputs_of
    from zenav.common.recording.sinks import McapSink, RerunSink
    from zenav.common.runtime.flags import process_parser, scenario_from_flags
    from zenav.common.runtime.inbox import Inbox
    from zenav.common.runtime.logs import RateLimitedLog
    from zenav.common.runtime.loop import Context

    args = process_parser(name, "bench").parse_args(["--scenario", str(tmp / "scenario.toml")])
    log = logging.getLogger(f"bench.{name}")
    log.setLevel(logging.ERROR)
    sc = scenario_from_flags(args)
    rerun, mcap = RerunSink(tmp / f"{name}.rrd", "bench"), McapSink(tmp / f"{name}.mcap")
    ctx = Context(name, args, sc, None, rerun, log, RateLimitedLog(log))
    shell = importlib.import_module(f"zenav.processes.{name}.shell").Shell(ctx)
    inputs = inputs_of(name, args.drive_with, points=sc.sensors.lidar3d is not None)
    inbox = Inbox(name, inputs, False, ctx.drops)
    feed = [(t, inbox.callback(t)) for t in {i.topic for i in inputs} if t != "clock"]
    feed.append(("clock", inbox.callback("clock")))
    return shell, inbox, feed, rerun, mcap


def _one_process_work(name: str, tmp: Path, topics: dict, last: int) -> dict:
    """Ticks 0..last of the recorded `topics` through process `name`: CPU ms per tick of its
    inputs, its on_tick and its outputs."""
    from zenav.common.protocol.topics import runs_at

    shell, inbox, feed, rerun, mcap = _open_shell(name, tmp)
    t_in = t_tick = t_out = 0.0
    for k in range(last + 1):
        c0 = cpu_clock()
        for topic_name, cb in feed:
            for raw in topics.get(topic_name, {}).get(k, ()):
                cb(raw)
        c1 = cpu_clock()
        t_in += c1 - c0
        got = inbox.take(k, 0.0) if runs_at(name, k) else None
        if got is None:
            continue
        c1 = cpu_clock()
        rerun.set_tick(k)
        outputs = list(shell.on_tick(k, got))
        c2 = cpu_clock()
        for topic_name, msg in outputs:
            mcap.write(topic_name, TOPICS[topic_name].msgtype, encode(msg, TOPICS[topic_name].msgtype),
                       tick_to_ns(k))
        c3 = cpu_clock()
        t_tick += c2 - c1
        t_out += c3 - c2
    mcap.close()
    rerun.close()
    n = last + 1
    return {"inputs_ms": 1e3 * t_in / n, "on_tick_ms": 1e3 * t_tick / n, "outputs_ms": 1e3 * t_out / n,
            "total_ms": 1e3 * (t_in + t_tick + t_out) / n}


def _sim_work(tmp: Path, topics: dict, last: int) -> dict:
    """Ticks 0..last of the sim's own loop on the run's recorded commands, no bus: sensing, the
    tick's messages encoded and written to MCAP, its Rerun logs, each recorded cmd_vel through its
    inbox callback, and the step (the same trajectory as the run's: same seed, same commands).
    CPU ms per tick of each part."""
    import logging

    import numpy as np

    from zenav.common.protocol import messages
    from zenav.common.protocol.topics import inputs_of
    from zenav.common.recording.sinks import McapSink, RerunSink
    from zenav.common.runtime.inbox import Inbox
    from zenav.common.runtime.logs import RateLimitedLog
    from zenav.common.scenario.load import load
    from zenav.processes.sim.core import SimCore, watchdog_command
    from zenav.processes.sim.shell import _log_tick, publish_frame
    from zenav.processes.tools.bench.cores import _Capture

    sc = load(str(tmp / "scenario.toml"))
    core = SimCore(sc, np.random.default_rng(sc.seed))
    rerun, mcap = RerunSink(tmp / "sim.rrd", "bench"), McapSink(tmp / "sim.mcap")
    outbox = _Capture(mcap)
    log = logging.getLogger("bench.sim")
    log.setLevel(logging.ERROR)
    commands = Inbox("sim", inputs_of("sim"), False, RateLimitedLog(log))
    commands.start_at(0)
    on_cmd = commands.callback("cmd_vel")
    recorded = topics.get("cmd_vel", {})
    t = dict.fromkeys(SIM_WORK_PARTS, 0.0)
    for k in range(last + 1):
        c0 = cpu_clock()
        frame = core.sense(with_scan=TOPICS["scan"].due(k))
        c1 = cpu_clock()
        publish_frame(outbox, core, frame)
        c2 = cpu_clock()
        rerun.set_tick(k)
        _log_tick(rerun, core, frame)
        c3 = cpu_clock()
        for raw in recorded.get(k, ()):
            on_cmd(raw)
        got = commands.take(k, 0.0)
        cmd = messages.twist_vw(got["cmd_vel"]) if got else watchdog_command(core.drive.v, sc.robot)
        c4 = cpu_clock()
        core.step(*cmd)
        c5 = cpu_clock()
        for part, dt in zip(t, (c1 - c0, c2 - c1, c3 - c2, c4 - c3, c5 - c4)):
            t[part] += dt
    mcap.close()
    rerun.close()
    n = last + 1
    out = {f"{part}_ms": 1e3 * v / n for part, v in t.items()}
    out["total_ms"] = sum(out.values())
    return out


def work_block(res: dict) -> dict | None:
    """The processes' own work per sim tick (process_work_ms on the first recorded run; the sim's
    from its compute-only figures where the run's work has none of its own) against what the
    pipeline spent per sim tick in CPU."""
    runs = get(res, "pipeline", "record", "runs") or []
    work = runs[0].get("work") if runs else None
    if not isinstance(work, dict) or "error" in work:
        return work
    sim_us = get(res, "sim_alone", "compute_only")
    sim_ms = None
    if isinstance(sim_us, dict) and "step_us" in sim_us:
        sim_ms = sum(sim_us[k]["median"] for k in ("sense_us", "step_us", "messages_us")) / 1e3
    per = {n: v["total_ms"] for n, v in work.items() if isinstance(v, dict) and "total_ms" in v}
    if "sim" not in per and sim_ms is not None:  # a recording without the sim's own replay
        per["sim"] = sim_ms
    cpu = get(res, "pipeline", "record", "cpu_s_per_sim_s_all", "median")
    spent = cpu * 1e3 / CLOCK_HZ if cpu else None
    total = sum(per.values())
    return {"by_process_ms_per_tick": per, "work_ms_per_tick": total, "pipeline_cpu_ms_per_tick": spent,
            "work_share_of_cpu": total / spent if spent else None,
            "rtf_bound_work_only": os.cpu_count() * 1e3 * DT_S / total if total else None,
            "detail": work}
