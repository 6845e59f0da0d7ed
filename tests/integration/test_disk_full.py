"""The disk fills mid-run: `--out` on a 1 MB tmpfs (the corridor's run records ~3.5 MB). The run goes on
and ends cleanly, the supervisor says which recording stopped where, and every file it kept under
a recording's own name reads (MCAP readers; `rerun rrd verify`); what could not be closed is kept
as `*.partial*`.

Needs root (it mounts the tmpfs; CI runs as root)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

from zenav.common.protocol.codec import decode
from zenav.common.recording.reader import read_mcap
from tests.integration.runs import no_run_left_behind  # noqa: F401 - a fixture, autouse
from tests.integration.runs import corridor, pids_of, rrd_verifies, start_run

TMPFS = "size=1m"
PROCESSES = ("sim", "estimator", "mapper", "planner", "controller")


def test_a_full_disk_stops_the_recordings_not_the_run(tmp_path):
    assert os.geteuid() == 0, "this test mounts a tmpfs: run it as root (CI does)"
    small = tmp_path / "small"
    small.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", TMPFS, "tmpfs", str(small)], check=True)
    try:
        out = small / "run"
        proc = start_run(out, "--scenario", str(corridor(tmp_path)))
        stdout, stderr = proc.communicate(timeout=400)
        assert proc.returncode == 0, stdout + stderr
        assert "Traceback" not in stdout + stderr, stderr
        assert not pids_of(f"zenav.processes.* .*{out}"), "processes outlived the run"
        assert "outcome: arrived   reached goal: True" in stdout, stdout  # what the supervisor heard
        # which recording stopped where, before the run's end. Which processes' MCAPs the full disk
        # cuts, and when, is a race between their writers (in 18 tries one stopped at t=0.00, and
        # once the planner's was never cut): some are (the disk holds a third of the run), and the
        # summary names the same ones
        stops = dict(re.findall(r"(\w+)\.mcap stopped at t=([\d.]+) s of the run's", stderr))
        assert stops and set(stops) <= set(PROCESSES), stderr
        end_s = float(re.search(r"of the run's ([\d.]+) s", stderr).group(1))
        assert all(0 <= float(t) < end_s - 1 for t in stops.values()), stops
        # every file kept under its own name reads
        for path in sorted(out.glob("*.mcap")):
            n = 0
            for _, msgtype, log_ns, raw in read_mcap(path):
                decode(raw, msgtype)
                n += 1
            # one cut at t=0 may hold no message (the disk was full before its first)
            assert n > 0 or path.name == "supervisor.mcap" or float(stops.get(path.stem, 1)) == 0, path
        for path in sorted(out.glob("*.rrd")):
            if not path.name.endswith(".partial.rrd"):
                assert rrd_verifies(path), path
        for path in sorted(out.glob("*.json")):
            json.loads(path.read_text())
        summary = json.loads((out / "summary.json").read_text())
        cut = {c["recording"]: c["stopped_at_s"] for c in summary.get("recordings_cut_short", [])}
        if summary["outcome"] != "running":  # summary.json itself fitted
            assert set(cut) == {f"{n}.mcap" for n in stops}, summary
    finally:
        subprocess.run(["umount", "-l", str(small)], check=False)


# Logs points, flushing on every call, into a .rrd on a 300 kB tmpfs, then closes and leaves as a
# process does; before the bounded flush, rerun's writer hung on most tries (flush, disconnect or
# clean-up never returned).
FILL_RRD = """
import sys, time, numpy as np
from pathlib import Path
import zenav.common.recording.sinks as sinks
from zenav.common.runtime.loop import exit_process
sinks.FLUSH_EVERY_S = 0.0
sink = sinks.RerunSink(Path(sys.argv[1]), "full")
t0 = time.monotonic()
for tick in range(100000):
    if time.monotonic() - t0 > 1.5:
        break
    sink.set_tick(tick)
    sink.points("p", np.random.rand(200, 3))
sink.close()
print("stopped:", sink.stopped)
exit_process(0)
"""


def test_a_rerun_recording_on_a_full_disk_stops_without_hanging_its_process(tmp_path):
    assert os.geteuid() == 0, "this test mounts a tmpfs: run it as root (CI does)"
    for attempt in range(3):
        small = tmp_path / f"small{attempt}"
        small.mkdir()
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(small)], check=True)
        try:
            done = subprocess.run([sys.executable, "-c", FILL_RRD, str(small / "x.rrd")],
                                  capture_output=True, text=True, timeout=60)
        finally:
            subprocess.run(["umount", "-l", str(small)], check=False)
        assert done.returncode == 0, done.stderr[-2000:]
        assert "stopped: None" not in done.stdout, done.stdout  # the disk did fill
