"""`zenav run --viewer ADDRESS`: every process streams its Rerun data live to a viewer (here the
`rerun` CLI listening for SDKs and saving what it receives), and the run's .rrd files are still
written whole; a viewer that is not there is one line and exit 2."""

import os
import signal
import subprocess
import sys
from pathlib import Path

from tests.integration.runs import ENV, no_run_left_behind, start_run  # noqa: F401 (fixture)
from tests.unit.test_recording_viewer import RERUN, entities_of
from zenav.common.recording.recovery import rrd_is_complete
from zenav.common.runtime.spawn import free_port

# one entity each process logs (the supervisor's after the run), as the layout shows them
FROM_EACH = {
    "sim": "/world/trail/ground_truth",
    "estimator": "/world/trail/ekf",
    "mapper": "/world/map",
    "planner": "/metrics/planner/query_time_s",
    "controller": "/metrics/cmd_vel",
    "supervisor": "/metrics/position_error/ekf",
}


def test_a_run_streams_every_process_to_the_viewer_and_still_writes_its_recordings(tmp_path):
    port = free_port()
    live = tmp_path / "live.rrd"
    saver = subprocess.Popen([RERUN, "--port", str(port), "--save", str(live)], env=ENV,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        run = start_run(tmp_path / "run", "--scenario", "default", "--set", "time_limit_s=2",
                        "--viewer", f"rerun+http://127.0.0.1:{port}/proxy")
        _, err = run.communicate(timeout=240)
        assert run.returncode == 1, err  # a time limit, not the goal: the run itself went through
    finally:
        os.killpg(saver.pid, signal.SIGINT)
        saver.wait(20)
    received = entities_of(live)
    for process, entity in FROM_EACH.items():
        assert entity in received, f"nothing from {process} reached the viewer"
        rrd = tmp_path / "run" / f"{process}.rrd"
        assert rrd_is_complete(rrd), f"{rrd.name} unfinished"
        assert entity in entities_of(rrd)
    assert any(p.startswith("/view/") for p in received)  # the layout came along


def test_a_viewer_that_is_not_there_is_one_line_and_exit_2(tmp_path):
    done = subprocess.run([sys.executable, "-m", "zenav.processes.supervisor", "run", "--out",
                           str(tmp_path / "run"), "--viewer", str(free_port())],
                          env=ENV, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0
    assert "nothing answers at rerun+http://127.0.0.1:" in done.stderr
    assert not Path(tmp_path / "run").exists()  # refused before anything started
