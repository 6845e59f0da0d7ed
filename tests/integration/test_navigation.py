"""Navigation end to end (issue 6): one seeded start/goal pair in `default`'s free space, driven with
the EKF and scan matching (ekf+map) through the real processes over zenoh; the footprint keeps its
clearance to the ground-truth solids, the plan carries its clearance, and planning is reported."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zenav.common.protocol import messages
from zenav.common.protocol.codec import decode
from zenav.common.scenario.params import PlannerParams
from zenav.common.recording.reader import read_mcap

REPO = Path(__file__).resolve().parents[2]
START, GOAL = (6.43, 5.33, 169.4), (4.2, 8.36, -49.7)  # pair 1 of `zenav sweep --pairs N` (--pairs-seed 6)


@pytest.fixture(scope="module")
def pair_run(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path_factory.mktemp("nav") / "pair"
    env = dict(os.environ, RERUN_ANALYTICS="0")
    result = subprocess.run(
        [sys.executable, "-m", "zenav.processes.supervisor", "run", "--scenario", "default", "--out", str(out),
         "--quiet", "--drive-with", "ekf+map", "--set", f"start=[{START[0]}, {START[1]}, {START[2]}]",
         "--set", f"goals=[{{pose=[{GOAL[0]}, {GOAL[1]}, {GOAL[2]}]}}]"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=400)
    return result, out


def test_a_seeded_pair_is_reached_with_clearance_and_no_collision(pair_run):
    result, out = pair_run
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0
    nav = summary["navigation"]
    assert nav["min_clearance_m"] >= 0.10  # ground-truth footprint to the world's solids
    assert nav["planning_queries"] >= 1 and nav["planning_time_p50_s"] > 0
    assert nav["planner"] == PlannerParams().planner and nav["motion_model"] == "se2"
    assert summary["path"]["tracking_dev_max_m"] <= 0.2  # against the plan in force


def test_every_published_plan_carries_a_clearance_of_at_least_the_minimum(pair_run):
    _, out = pair_run
    seen = 0
    for _, msgtype, _, raw in read_mcap(out / "planner.mcap", ["/carter/plan"]):
        msg = decode(raw, msgtype)
        if msg.poses:
            z = messages.path_z(msg)
            # a kept stretch of an older plan may have come closer (down to the blocked threshold)
            assert z.min() >= PlannerParams().blocked_clearance_m - 1e-9
            assert np.isfinite(messages.path_xyyaw(msg)).all()
            seen += 1
    assert seen > 10
