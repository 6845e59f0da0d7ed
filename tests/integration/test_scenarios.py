"""Scenarios end to end over the real pipeline: the study's fork collision with only the 2D LiDAR,
and a user's own file (a layout and two goals no built-in has) driven without any code change."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def zenav(*args, timeout=400) -> subprocess.CompletedProcess:
    env = dict(os.environ, RERUN_ANALYTICS="0")
    return subprocess.run([sys.executable, "-m", "zenav.processes.supervisor", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_forks_with_only_the_2d_lidar_collides_with_a_fork(tmp_path):
    out = tmp_path / "forks"
    result = zenav("run", "--scenario", "forks", "--out", str(out), "--quiet")
    assert result.returncode == 1, result.stdout + result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "collision" and summary["collisions"] >= 1
    assert summary["collided_with"] and all("fork" in n for n in summary["collided_with"])
    assert not summary["reached_goal"]


USER_SCENARIO = """
name = "mine"
description = "an L-shaped room with a pallet island, two goals"
seed = 4
time_limit_s = 120.0
start = [1.0, 1.0, 90.0]

[[goals]]
pose = [1.2, 5.0, 0.0]

[[goals]]
pose = [5.0, 5.2, 0.0]

[noise]
profile = "study"

[world]
size_m = [7.0, 7.0]

[[world.boxes]]
center = [5.0, 1.75]
size = [4.0, 3.5]
height_m = 2.0

[[world.pallets]]
center = [3.0, 3.2]
size = [1.0, 1.0]
height_m = 1.2
"""


def test_a_users_scenario_file_runs_through_its_goals_in_order(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(textwrap.dedent(USER_SCENARIO))
    out = tmp_path / "mine"
    result = zenav("run", "--scenario", str(path), "--out", str(out), "--quiet")
    summary = json.loads((out / "summary.json").read_text())
    assert result.returncode == 0, result.stdout + result.stderr
    assert summary["scenario"] == "mine" and summary["reached_goal"] and summary["collisions"] == 0
    assert summary["goals_visited"] == 2
