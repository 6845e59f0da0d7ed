"""Navigation over many start/goal pairs: N seeded pairs in a scenario's free space, one `zenav run`
each (driving with the EKF), and the figures that judge it, per run and over all runs.

    python -m zenav.processes.tools.eval_navigation --pairs 20 --out /tmp/me/eval [--scenario default]
        [--set K=V]

Pairs are drawn with numpy's default_rng(seed): x, y uniform on the floor, heading uniform, kept
when the circumscribed circle plus `--margin` m is clear of every solid and start and goal are at
least 3 m apart. Prints one line per run and writes eval.json under --out.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from zenav.common.scenario.load import load
from zenav.common.scenario.world import obstacle_footprints, point_in_obstacles
from zenav.processes.tools import REPO


def draw_pairs(scenario, n: int, seed: int, margin_m: float) -> list[tuple[tuple, tuple]]:
    """n (start, goal) pairs of (x [m], y [m], yaw [deg]) in free space."""
    rng = np.random.default_rng(seed)
    sx, sy = scenario.world.size_m
    feet = obstacle_footprints(scenario)
    keep = scenario.robot.circumscribed_radius_m + margin_m

    def free_pose():
        while True:
            x, y = rng.uniform(keep, sx - keep), rng.uniform(keep, sy - keep)
            if point_in_obstacles(feet, x, y, keep) is None:
                return round(float(x), 2), round(float(y), 2), round(float(rng.uniform(-180, 180)), 1)

    pairs = []
    while len(pairs) < n:
        a, b = free_pose(), free_pose()
        if math.hypot(a[0] - b[0], a[1] - b[1]) >= 3.0:
            pairs.append((a, b))
    return pairs


def run_one(scenario: str, start, goal, out: Path, sets: list[str], timeout_s: float) -> dict:
    """One run; start/goal None: the scenario's own."""
    cmd = [sys.executable, "-m", "zenav.processes.supervisor", "run", "--scenario", scenario, "--out", str(out),
           "--quiet"]
    if start is not None:
        cmd += ["--set", f"start=[{start[0]}, {start[1]}, {start[2]}]",
                "--set", f"goals=[{{pose=[{goal[0]}, {goal[1]}, {goal[2]}]}}]"]
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ, RERUN_ANALYTICS="0")
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout_s)
    if not (out / "summary.json").exists():
        return {"rc": proc.returncode, "error": proc.stderr[-400:]}
    return dict(_read(out), rc=proc.returncode)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="default")
    p.add_argument("--pairs", type=int, default=20)
    p.add_argument("--seed", type=int, default=6)
    p.add_argument("--margin", type=float, default=0.3, help="[m] beyond the circumscribed circle")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--timeout", type=float, default=400.0)
    p.add_argument("--as-is", action="store_true", help="one run of the scenario's own start and goals")
    args = p.parse_args(argv)
    sc = load(args.scenario)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    pairs = [(None, None)] if args.as_is else draw_pairs(sc, args.pairs, args.seed, args.margin)
    for i, (a, b) in enumerate(pairs):
        out = args.out / f"run{i:02d}"
        r = run_one(args.scenario, a, b, out, args.set, args.timeout)
        if a is None:
            a, b = sc.start, sc.goals[-1].pose
        r.update(start=a, goal=b)
        rows.append(r)
        print(f"{i:2d} {a} -> {b}: " + ", ".join(f"{k}={_fmt(r.get(k))}" for k in
              ("reached", "collisions", "max_dev_m", "min_clearance_m", "planning_time_p50_s", "replans",
               "ekf_max_pos_err_m")), flush=True)
    times = [t for r in rows for t in r.get("planning_times_s", [])]
    agg = {
        "runs": len(rows),
        "reached": sum(bool(r.get("reached")) for r in rows),
        "collisions": sum(r.get("collisions") or 0 for r in rows),
        "worst_max_dev_m": max((r["max_dev_m"] for r in rows if r.get("max_dev_m") is not None), default=None),
        "runs_max_dev_le_0_10": sum((r.get("max_dev_m") or 9) <= 0.10 for r in rows),
        "worst_min_clearance_m": min((r["min_clearance_m"] for r in rows if r.get("min_clearance_m") is not None),
                                     default=None),
        "planning_time_p50_s": float(np.median(times)) if times else None,
        "planning_queries": len(times),
    }
    print(json.dumps(agg, indent=1))
    (args.out / "eval.json").write_text(json.dumps({"aggregate": agg, "runs": rows}, indent=1))
    return 0


def _read(out: Path) -> dict:
    s = json.loads((out / "summary.json").read_text())
    nav = s.get("navigation", {})
    return {"reached": s["reached_goal"], "collisions": s["collisions"], "max_dev_m": s["path"]["max_dev_m"],
            "completion_s": s["path"]["completion_time_s"],
            "min_clearance_m": nav.get("min_clearance_m"), "planning_time_p50_s": nav.get("planning_time_p50_s"),
            "planning_times_s": s["process_stats"].get("planner", {}).get("planning_time_s", []),
            "replans": s["replans"], "ekf_max_pos_err_m": s["estimation"].get("ekf", {}).get("max_pos_err_m")}


def _fmt(v):
    return f"{v:.3f}" if isinstance(v, float) else str(v)


if __name__ == "__main__":
    raise SystemExit(main())
