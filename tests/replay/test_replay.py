"""Golden recordings through the real processes over zenoh: any change to a process's output fails
here with the first divergence printed; a parameter change must be caught; lockstep runs repeat."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from zenav.common.protocol.topics import TOPICS
from zenav.common.recording.compare import topic_hashes
from zenav.common.recording.reader import load_run, to_toml
from zenav.common.recording.versions import version_drift

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "recordings" / "golden"
GOLDEN_RUNS = sorted(p.name for p in GOLDEN.iterdir() if (p / "scenario.json").is_file())
TIMEOUT_S = 240


def python_m(module: str, *args: str, timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess:
    env = dict(os.environ, RERUN_ANALYTICS="0")
    return subprocess.run([sys.executable, "-m", module, *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def recorded_versions(golden: Path) -> str:
    """Beside a divergence: the libraries that moved since the golden was recorded, if any."""
    drift = version_drift(json.loads((golden / "summary.json").read_text()).get("versions"))
    return f"\n{drift}" if drift else ""


def test_there_are_golden_recordings_and_they_are_small():
    assert len(GOLDEN_RUNS) >= 2
    total = sum(f.stat().st_size for f in GOLDEN.rglob("*") if f.is_file())
    assert total < 3e6, f"golden recordings take {total / 1e6:.1f} MB; keep them under 3 MB"


@pytest.mark.parametrize("name", GOLDEN_RUNS)
def test_replay_of_a_golden_recording_reproduces_every_process_output(name, tmp_path):
    done = python_m("zenav.processes.tools.replay", str(GOLDEN / name), "--out", str(tmp_path / "replay"))
    # a failure prints replay's own report: the table and the first divergence (topic, tick, field)
    assert done.returncode == 0, f"replay of {name} diverged (refresh deliberately with " \
                                 f"`zenav replay --refresh-golden {name}`){recorded_versions(GOLDEN / name)}:" \
                                 f"\n{done.stdout}\n{done.stderr}"
    result = json.loads((tmp_path / "replay" / "replay.json").read_text())
    assert result["ok"] and result["problem"] is None
    recorded = load_run(GOLDEN / name)
    # every downstream topic was compared over the whole recording, byte for byte
    for topic in ("estimate/ekf", "map", "costmap", "plan", "cmd_vel"):
        stats = result["topics"][topic]
        assert stats["compared"] == stats["identical"] > 0
        assert stats["compared"] == sum(len(v) for v in recorded.topics()[topic].values())
    assert result["last_tick"] == recorded.last_tick("clock")


def test_a_changed_parameter_makes_replay_name_the_first_divergence_and_fail(tmp_path):
    name = GOLDEN_RUNS[0]
    done = python_m("zenav.processes.tools.replay", str(GOLDEN / name), "--process", "estimator", "--last-tick", "60",
                    "--set", "ekf.q_v_m2ps3=40.0", "--out", str(tmp_path / "replay"))
    assert done.returncode == 1, done.stdout + done.stderr
    first = next(line for line in done.stdout.splitlines() if line.startswith("FIRST DIVERGENCE"))
    assert "estimate/ekf at tick" in first and "field " in first and "recorded " in first
    assert "replayed " in first
    result = json.loads((tmp_path / "replay" / "replay.json").read_text())
    # the modes that do not use the parameter still match exactly
    assert result["topics"]["estimate/odom_only"]["first"] is None
    assert result["topics"]["estimate/dead_reckoning"]["first"] is None


def test_diff_of_two_goldens_shows_summaries_and_the_first_divergence(capsys):
    from zenav.processes.tools.replay import diff_main

    a, b = (str(GOLDEN / n) for n in GOLDEN_RUNS[:2])
    assert diff_main([a, b]) == 1
    out = capsys.readouterr().out
    assert "estimation.ekf.rms_pos_err_m" in out
    assert "FIRST DIVERGENCE: " in out
    assert diff_main([a, a]) == 0
    assert "every common topic is identical" in capsys.readouterr().out


def test_lockstep_runs_repeat_the_golden_message_for_message_and_another_seed_does_not(tmp_path):
    """The scenario and seed of a golden recording, run now beside another run (load): every
    payload on every topic at every tick is the golden's; a different seed changes them."""
    golden = GOLDEN / GOLDEN_RUNS[0]
    scenario = json.loads((golden / "scenario.json").read_text())
    (tmp_path / "scenario.toml").write_text(to_toml({k: v for k, v in scenario.items() if k != "source"}))
    drive_with = json.loads((golden / "summary.json").read_text())["drive_with"]
    env = dict(os.environ, RERUN_ANALYTICS="0")
    runs = {"same": [], "other": ["--seed", "7"]}
    procs = {k: subprocess.Popen([sys.executable, "-m", "zenav.processes.supervisor", "run", "--quiet",
                                  "--out", str(tmp_path / k), "--scenario", str(tmp_path / "scenario.toml"),
                                  "--drive-with", drive_with, "--set", "time_limit_s=1.5", *extra],
                                 cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
             for k, extra in runs.items()}
    for k, p in procs.items():
        out, _ = p.communicate(timeout=TIMEOUT_S)
        summary = json.loads((tmp_path / k / "summary.json").read_text())
        assert summary["outcome"] == "timeout", out.decode()[-2000:]
    ref, same, other = load_run(golden), load_run(tmp_path / "same"), load_run(tmp_path / "other")
    last = same.last_tick("clock")
    assert last == 90
    # told to stop, each process still handles the ticks the run reached (loop._drain): the mapper,
    # which the sim does not wait for, records the scan of the last tick too, the planner its last
    assert same.last_tick("map") == same.last_tick("costmap") == last
    assert same.last_tick("plan") == max(k for k in range(last + 1) if TOPICS["plan"].due(k))

    def hashes(rec):  # the time limit only moves the timeout event; everything else is compared
        return {t: topic_hashes({k: v for k, v in ticks.items() if k <= last})
                for t, ticks in rec.topics().items() if t != "events"}

    h_ref, h_same, h_other = hashes(ref), hashes(same), hashes(other)
    assert {"clock", "odom", "imu", "scan", "estimate/ekf", "map", "costmap", "plan", "cmd_vel"} <= set(h_ref)
    diverged = [t for t in h_ref if h_ref[t] != h_same.get(t)]
    assert not diverged, f"same seed, different payloads on {diverged} (refresh the golden if a " \
                         f"process changed on purpose: zenav replay --refresh-golden){recorded_versions(golden)}"
    assert h_ref["odom"] != h_other["odom"] and h_ref["imu"] != h_other["imu"]
    assert h_ref["estimate/ekf"] != h_other["estimate/ekf"]
