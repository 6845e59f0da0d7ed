"""`zenav sweep` end to end, short runs (a 2 s time limit): the local executor with two runs at once,
the same sweep on a local Ray instance (`ray.init(num_cpus=2)`) with one run's supervisor killed
mid-run, and the figures of both equal run for run (lockstep is deterministic, and two runs at once
never hear each other: each has its own port and namespace). An unreachable Ray address is one
line, exit 2."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from zenav.common.runtime.spawn import free_port
from zenav.processes.tools.sweep.aggregate import FIGURES

from tests.integration.runs import pids_of

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, RERUN_ANALYTICS="0")
AXES = ["--seeds", "1-2", "--set", "time_limit_s=2"]
RAY_DRIVER = ("import sys, ray\n"
              "ray.init(num_cpus=2, include_dashboard=False)\n"
              "from zenav.processes.tools.sweep.cli import main\n"
              "sys.exit(main(sys.argv[1:]))\n")
KILLED = 1  # the run whose supervisor is SIGKILLed once, mid-run


def read(out: Path) -> dict:
    return json.loads((out / "sweep.json").read_text())


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    done = subprocess.run([sys.executable, "-m", "zenav.processes.tools.sweep", *AXES, "--jobs", "2",
                           "--out", str(out)], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    return out, done


def kill_once(driver: subprocess.Popen, killed: list) -> None:
    """SIGKILL the supervisor of run KILLED (found by its namespace) a few seconds into its run."""
    pattern = f"zenav.processes.supervisor run .*--namespace sweep{driver.pid}r{KILLED} "
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and driver.poll() is None:
        pids = pids_of(pattern)
        if pids:
            time.sleep(3.0)
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])
            return
        time.sleep(0.2)


@pytest.fixture(scope="module")
def on_ray(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "ray"
    driver = subprocess.Popen([sys.executable, "-c", RAY_DRIVER, *AXES, "--ray", "auto", "--out", str(out)],
                              cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed: list = []
    killer = threading.Thread(target=kill_once, args=(driver, killed))
    killer.start()
    stdout, stderr = driver.communicate(timeout=600)
    killer.join()
    assert driver.returncode == 0, stdout + stderr
    return out, killed


def test_the_local_sweep_writes_its_runs_and_reports(local):
    out, done = local
    result = read(out)
    assert result["executor"]["kind"] == "local" and result["executor"]["jobs"] == 2
    assert [r["run_id"] for r in result["runs"]] == ["default.ekf+map.s1", "default.ekf+map.s2"]
    for r in result["runs"]:
        assert r["status"] == "done" and r["cpu_s"] > 0 and (out / "runs" / r["run_id"] / "sim.mcap").exists()
    cell = result["cells"]["default | ekf+map"]
    assert cell["runs"] == 2 and cell["figures"]["map_iou"]["worst_run"] in {r["run_id"] for r in result["runs"]}
    assert "data:image/png;base64," in (out / "report.html").read_text()
    assert "### default | ekf+map" in (out / "report.md").read_text()
    assert "sweep: 2/2 runs done, 0 failed" in done.stderr


def test_every_figure_is_a_key_of_a_real_summary(local):
    out, _ = local
    summary = json.loads((out / "runs" / "default.ekf+map.s1" / "summary.json").read_text())
    for name, (path, _, _) in FIGURES.items():
        node = summary
        for key in path[:-1]:
            node = node[key]
        assert path[-1] in node, name


def test_ray_runs_give_the_local_figures_run_for_run_and_a_killed_run_is_retried(local, on_ray):
    (out_local, _), (out_ray, killed) = local, on_ray
    a, b = read(out_local), read(out_ray)
    assert killed, "the killer never found the supervisor of the run to kill"
    assert b["executor"]["kind"] == "ray" and b["executor"]["cpus_per_run"] == 2
    for ra, rb in zip(a["runs"], b["runs"], strict=True):
        assert ra["run_id"] == rb["run_id"] and rb["status"] == "done"
        assert ra["figures"] == rb["figures"], ra["run_id"]
        assert (out_ray / "runs" / rb["run_id"] / "sim.mcap").exists()  # the folder came back
    assert [r["attempts"] for r in b["runs"]] == [1, 2]
    assert b["retried_runs"] == [b["runs"][KILLED]["run_id"]]


def test_a_started_again_sweep_skips_the_complete_runs(local):
    out, _ = local
    done = subprocess.run([sys.executable, "-m", "zenav.processes.tools.sweep", *AXES, "--out", str(out)],
                          cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert read(out)["skipped_runs"] == 2


def test_an_unreachable_ray_address_is_one_line_and_exit_2(tmp_path):
    done = subprocess.run([sys.executable, "-m", "zenav.processes.tools.sweep", "--ray",
                           f"127.0.0.1:{free_port()}", "--out", str(tmp_path / "s")], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "unreachable" in done.stderr
