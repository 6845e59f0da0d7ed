"""`zenav compare` end to end: four real runs (the three estimates driven blind and ekf+map, a 5 s
time limit), the report files, and every number in compare.json traced back to the runs'
summary.json and TUM trajectories."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
MODES = ("ekf", "odom_only", "dead_reckoning", "ekf+map")
ESTIMATION_KEYS = ("mean_pos_err_m", "rms_pos_err_m", "max_pos_err_m", "mean_heading_err_rad", "rms_heading_err_rad")
PATH_KEYS = ("reference_dev_mean_m", "reference_dev_p95_m", "reference_dev_max_m", "reference_within_0_1_pct",
             "reference_within_0_2_pct", "reference_within_0_5_pct", "tracking_dev_mean_m", "tracking_dev_max_m",
             "replans", "replans_off_plan", "length_m", "smoothness_rad", "completion_time_s")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    env = dict(os.environ, RERUN_ANALYTICS="0")
    done = subprocess.run([sys.executable, "-m", "zenav.processes.tools.compare", "--scenario", "default", "--seeds", "1",
                           "--out", str(out), "--set", "time_limit_s=5"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr
    return out, done.stdout


def test_compare_writes_the_report_the_html_and_the_figures(report):
    out, stdout = report
    for name in ("report.md", "report.html", "compare.json", "default_trajectories.png", "default_errors.png",
                 "path_bars.png"):
        assert (out / name).stat().st_size > 0, name
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 3
    assert "[3/4] default: driving with dead_reckoning, seed 1" in stdout
    assert "[4/4] default: driving with ekf+map, seed 1" in stdout


def tum(path: Path) -> dict[float, np.ndarray]:
    return {round(row[0], 6): row[1:3] for row in np.loadtxt(path, ndmin=2)}


def test_every_number_in_compare_json_is_the_runs(report):
    out, _ = report
    result = json.loads((out / "compare.json").read_text())
    tables = result["scenarios"]["default"]
    md = (out / "report.md").read_text()
    for mode in MODES:
        run = out / "default" / f"{mode}-s1"
        summary = json.loads((run / "summary.json").read_text())
        assert summary["drive_with"] == mode
        base = mode.removesuffix("+map")  # the estimator driven by
        t1, t2 = tables["table1"][mode], tables["table2"][mode]
        for key in ESTIMATION_KEYS:
            assert t1[key]["values"] == [summary["estimation"][base][key]], (mode, key)
            assert f"{summary['estimation'][base][key]:.4f}" in md
        # the drive pose: blind, the estimate itself; ekf+map, the estimate moved by map_odom
        loc = summary["localization"]
        assert loc["map_corrected"] == mode.endswith("+map")
        if not loc["map_corrected"]:
            assert loc["rms_pos_err_m"] == summary["estimation"][base]["rms_pos_err_m"]
        assert t2["drive_pose_rms_m"]["values"] == [loc["rms_pos_err_m"]]
        # how it ended (5 s of a ~25 m route: a timeout, unless it collided) and where
        assert t2["outcome"] == ["collision" if summary["collisions"] else "timeout"]
        gt_end = np.loadtxt(run / "trajectories" / "ground_truth.tum", ndmin=2)[-1, 1:3]
        assert t2["end_xy_m"] == [summary["end_xy_m"]]
        assert summary["end_xy_m"] == pytest.approx(gt_end, abs=1e-6)
        goal = json.loads((run / "scenario.json").read_text())["goals"][-1]["pose"]
        assert t2["end_to_goal_m"]["values"] == [pytest.approx(np.hypot(*(gt_end - goal[:2])), abs=1e-5)]
        assert f"| {mode} |" in md
        for key in PATH_KEYS:
            assert t2[key]["values"] == [summary["path"][key]], (mode, key)
        assert t2["collisions"]["values"] == [summary["collisions"]]
        # ATE from the TUM files, computed here independently: matching stamps, no alignment
        gt, est = tum(run / "trajectories" / "ground_truth.tum"), tum(run / "trajectories" / f"{base}.tum")
        common = sorted(set(gt) & set(est))
        ate = float(np.sqrt(np.mean([np.sum((est[t] - gt[t]) ** 2) for t in common])))
        assert t1["ate_m"]["values"][0] == pytest.approx(ate, rel=1e-9)
        # with no alignment ATE is the RMS position error the run reported (TUM rounds to 1e-6 m)
        assert ate == pytest.approx(summary["estimation"][base]["rms_pos_err_m"], rel=0.01)
    ekf = json.loads((out / "default" / "ekf-s1" / "summary.json").read_text())["estimation"]["ekf"]
    assert tables["table1"]["ekf"]["nees_mean"]["values"] == [ekf["nees_mean"]]
    assert tables["table1"]["ekf"]["nees_inside"] == [ekf["nees_inside"]]
    assert ekf["nees_band"][0] < ekf["nees_band"][1]
