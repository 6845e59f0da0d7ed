"""`zenav compare`: the study's three estimation modes driven blind, and ekf+map, as one report.

    zenav compare [--scenario NAME] [--seeds N] [--out DIR] [--variant NAME ...] [--set KEY=VALUE ...]

Runs the scenario once per `--drive-with` mode and seed, one after the other, each as its own
`zenav run` (python -m zenav.processes.supervisor run ... --out DIR/<scenario>/<mode>-s<seed>),
then reads the runs back and writes DIR/compare.json (every number), DIR/report.md and
DIR/report.html (the same tables, the figures embedded) and the figures as PNG (compare_report).
The modes (COMPARE_MODES) are the study's: ekf, odom_only and dead_reckoning each driven blind, by
its own estimate with no map correction (the mapper still maps, the planner plans on that map), and
beside them ekf+map, the EKF moved into the map frame by the mapper's scan matching (`zenav run`'s
default).
- Table 1, per mode, of the estimator it drove by: mean and RMS position and heading error against
  ground truth, max position error, ATE, RPE over 1 m, NEES (EKF);
- Table 2, per mode driving: ground truth's deviation from the first plan to each goal (mean, p95,
  max; share within 0.1/0.2/0.5 m while moving) and from the plan in force (mean, max), replans
  and those off the plan, path length, smoothness, completion time, collisions, the RMS error
  of the pose driven by (blind: the estimate; +map: moved by map_odom), and how each run ended
  (reached goal, collision, timeout, stopped off goal, a crash) with where: ground truth x, y at the
  end and its distance to the last goal;
- figures: trajectories (plan, ground truth, estimate) per mode; histograms of position and heading
  error per mode; bars of mean/max deviation from the first plan, path length and completion time.
  With several seeds, every figure shows the mean and the spread (one standard deviation) over seeds.
A variant scenario (by default `high_noise` beside `study`, when it exists) is run the same way and
shown beside the main one.

ATE is the RMSE of position over ticks with no alignment (the start pose is known and shared, so
aligning would hide the drift being measured); `evo_ape tum ground_truth.tum ekf.tum` (no -a) gives
the same number from the TUM files. RPE is evo's: pairs of poses 1 m of ground-truth path apart,
translation part of (gt_i^-1 gt_j)^-1 (est_i^-1 est_j), RMSE; `evo_rpe tum ground_truth.tum ekf.tum
--delta 1 --delta_unit m --pairs_from_reference` gives the same number (evo's default pairs along
the estimate's path instead).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from zenav.common.errors import ZenavError
from zenav.common.runtime.flags import OneLineParser
from zenav.common.evaluation.metrics import read_tum
from zenav.common.geometry import wrap_angle
from zenav.common.protocol.topics import (DEFAULT_NAMESPACE, DRIVE_MODES, ESTIMATE_MODES, MAP_SUFFIX,
                                          drive_estimate)
from zenav.processes.tools import REPO
from zenav.processes.tools.compare_report import (
    TABLE1,
    TABLE2,
    bar_figure,
    figures,
    tables_md,
    write_report,
)

RPE_DELTA_M = 1.0
# the study's three estimators driving blind, and the EKF with scan matching (zenav run's default)
COMPARE_MODES = (*ESTIMATE_MODES, "ekf" + MAP_SUFFIX)
DEFINITIONS = {"blind": "ekf, odom_only, dead_reckoning: driven by that estimate alone",
               "+map": "driven by the estimate moved into the map frame by map_odom",
               "ended": "reached goal, collision, timeout, stopped off goal (arrived by the estimate, ground "
                        "truth not within goal_reached_m) or a crash; end_xy_m: ground truth at the end",
               "ate": "RMSE of position [m], no alignment (start pose known)",
               "rpe_1m": "RMSE of relative translation [m], pairs 1 m of ground-truth path apart",
               "nees": "mean over ticks of e^T P^-1 e over (x, y, yaw); band: 95 % for the mean, "
                       "effective sample count"}


# ---- the figures of one run, from its folder --------------------------------------------------
def se2(poses: np.ndarray) -> np.ndarray:
    """(N, 3) (x, y, yaw) -> (N, 3, 3) homogeneous transforms world_from_base."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    T = np.zeros((len(poses), 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 0, 2], T[:, 1, 2], T[:, 2, 2] = poses[:, 0], poses[:, 1], 1.0
    return T


def associate(t_ref: np.ndarray, t_est: np.ndarray, max_dt_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Indices (i_ref, i_est) of samples with the same stamp (within max_dt_s), as evo associates."""
    j = np.clip(np.searchsorted(t_est, t_ref), 0, len(t_est) - 1)
    jm = np.clip(j - 1, 0, len(t_est) - 1)
    j = np.where(np.abs(t_est[jm] - t_ref) < np.abs(t_est[j] - t_ref), jm, j)
    ok = np.abs(t_est[j] - t_ref) <= max_dt_s
    return np.nonzero(ok)[0], j[ok]


def ate_m(gt: np.ndarray, est: np.ndarray) -> float:
    """RMSE [m] of position, no alignment. gt, est: (N, 3) associated poses."""
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - gt[:, :2]) ** 2, axis=1))))


def rpe_pairs(gt: np.ndarray, delta_m: float) -> list[tuple[int, int]]:
    """evo's filter_pairs_by_path (all_pairs=False): consecutive indices, from the first, delta_m of
    gt path apart."""
    steps = np.linalg.norm(np.diff(gt[:, :2], axis=0), axis=1)
    ids, run = [0], 0.0
    for i, d in enumerate(steps, start=1):
        run += d
        if run >= delta_m:
            ids.append(i)
            run = 0.0
    return list(zip(ids, ids[1:]))


def rpe_m(gt: np.ndarray, est: np.ndarray, delta_m: float = RPE_DELTA_M) -> float | None:
    """RMSE [m] of the translation of (gt_i^-1 gt_j)^-1 (est_i^-1 est_j) over rpe_pairs."""
    pairs = rpe_pairs(gt, delta_m)
    if not pairs:
        return None
    G, E = se2(gt), se2(est)
    i, j = np.array(pairs).T
    rel_g = np.linalg.inv(G[i]) @ G[j]
    rel_e = np.linalg.inv(E[i]) @ E[j]
    err = np.linalg.inv(rel_g) @ rel_e
    return float(np.sqrt(np.mean(np.sum(err[:, :2, 2] ** 2, axis=1))))


def read_finished_run(run_dir: Path) -> dict:
    """A finished run: its summary, and per estimator the per-tick errors, ATE, RPE, trajectory."""
    from zenav.common.evaluation.series import plans as plan_series
    from zenav.common.recording.reader import read_run

    summary = json.loads((run_dir / "summary.json").read_text())
    t_gt, gt = read_tum(run_dir / "trajectories" / "ground_truth.tum")
    modes = {}
    for mode in ESTIMATE_MODES:
        f = run_dir / "trajectories" / f"{mode}.tum"
        if not f.exists():
            continue
        t_est, est = read_tum(f)
        i, j = associate(t_gt, t_est)
        g, e = gt[i], est[j]
        modes[mode] = {"pos_err": np.linalg.norm(e[:, :2] - g[:, :2], axis=1),
                       "heading_err": np.abs(wrap_angle(e[:, 2] - g[:, 2])),
                       "ate_m": ate_m(g, e), "rpe_1m_m": rpe_m(g, e), "xy": e[:, :2]}
    plans = plan_series(read_run(run_dir, ("planner",), ("plan",), DEFAULT_NAMESPACE))
    return {"summary": summary, "gt_xy": gt[:, :2], "modes": modes,
            "plans_xy": [plan[:, :2] for _, plan in plans],
            "t_gt": t_gt, "gt": gt, "plans": plans}


def run_figures(run: dict) -> tuple[dict, dict]:
    """(Table 1 row of the driving estimator, Table 2 row of the drive) of one run."""
    s = run["summary"]
    base = drive_estimate(s["drive_with"])  # the estimator driven by: ekf for both ekf and ekf+map
    est = dict(s["estimation"].get(base, {}))
    m = run["modes"].get(base)
    if m is not None:
        est.update(ate_m=m["ate_m"], rpe_1m_m=m["rpe_1m_m"])
    if base != "ekf":
        est["nees_mean"] = None
    drive = {k: s["path"].get(k) for k, _ in TABLE2 if k not in ("collisions", "drive_pose_rms_m")}
    # the pose the planner and controller drove by: blind, the estimate; +map, moved by map_odom
    drive.update(collisions=s["collisions"], reached_goal=s["reached_goal"],
                 drive_pose_rms_m=(s.get("localization") or {}).get("rms_pos_err_m"),
                 outcome=run_outcome(s), end_xy_m=s.get("end_xy_m"), end_to_goal_m=s.get("end_to_goal_m"))
    return {k: est.get(k) for k, _ in TABLE1} | {"nees_inside": est.get("nees_inside") if base == "ekf" else None,
                                                  "nees_band": est.get("nees_band") if base == "ekf" else None}, drive


def run_outcome(summary: dict) -> str:
    """How a run ended: "reached goal", "collision", "timeout", "stopped off goal" (the controller
    arrived by its estimate, ground truth is not within goal_reached_m), else the supervisor's
    outcome (a crash, interrupted)."""
    if summary["collisions"]:
        return "collision"
    if summary["reached_goal"]:
        return "reached goal"
    if summary["outcome"] == "arrived":
        return "stopped off goal"
    return summary["outcome"]


def stats(values: list) -> dict:
    """mean, std (over seeds, ddof 0) and every value; None where no run had the figure."""
    vals = [float(v) for v in values if v is not None]
    if not vals:
        return {"mean": None, "std": None, "values": values}
    return {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "values": values}


# ---- running -----------------------------------------------------------------------------------
def run_scenario(scenario: str, mode: str, seed: int, out: Path, sets: list[str], progress: str,
                 reuse: bool = False) -> Path:
    run_dir = out / Path(scenario).stem / f"{mode}-s{seed}"
    if reuse and (run_dir / "summary.json").exists():
        print(f"{progress} {scenario}: driving with {mode}, seed {seed}: reusing {run_dir}", flush=True)
        return run_dir
    cmd = [sys.executable, "-m", "zenav.processes.supervisor", "run", "--scenario", scenario, "--drive-with", mode,
           "--seed", str(seed), "--out", str(run_dir), "--quiet"]
    for item in sets:
        cmd += ["--set", item]
    print(f"{progress} {scenario}: driving with {mode}, seed {seed} ...", end="", flush=True)
    t0 = time.monotonic()
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(run_dir.parent / f"{mode}-s{seed}.log", "w") as log:
        code = subprocess.run(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT).returncode
    done = (run_dir / "summary.json").exists()
    status = "no summary" if not done else ("reached goal" if code == 0 else f"exit {code}")
    print(f" {status} ({time.monotonic() - t0:.0f} s wall)", flush=True)
    return run_dir


def compare_scenario(runs: dict[str, list[dict]]) -> dict:
    """Tables of one scenario: {mode: {figure: stats over seeds}} for the estimator and the drive."""
    table1, table2 = {}, {}
    for mode, rs in runs.items():
        rows = [run_figures(r) for r in rs]
        table1[mode] = {k: stats([r[0].get(k) for r in rows]) for k, _ in TABLE1}
        table1[mode]["nees_inside"] = [r[0]["nees_inside"] for r in rows]
        table1[mode]["nees_band"] = [r[0]["nees_band"] for r in rows]
        table2[mode] = {k: stats([r[1].get(k) for r in rows]) for k, _ in TABLE2}
        table2[mode]["reached_goal"] = [r[1]["reached_goal"] for r in rows]
        table2[mode]["outcome"] = [r[1]["outcome"] for r in rows]
        table2[mode]["end_xy_m"] = [r[1]["end_xy_m"] for r in rows]
        table2[mode]["end_to_goal_m"] = stats([r[1]["end_to_goal_m"] for r in rows])
    return {"table1": table1, "table2": table2}




def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="zenav compare", description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="default", help="built-in name or path to a .toml")
    p.add_argument("--seeds", type=int, default=1, help="runs per mode: the scenario's seed, +1, ...")
    p.add_argument("--out", type=Path, default=None, help="report folder (default recordings/compare-<scenario>)")
    p.add_argument("--modes", default=",".join(COMPARE_MODES),
                   help="comma-separated --drive-with modes (default %(default)s)")
    p.add_argument("--variant", action="append", default=None, metavar="NAME",
                   help="another scenario beside it (default: high_noise beside study, when it exists)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to every run")
    p.add_argument("--reuse", action="store_true", help="keep runs already in DIR (a summary.json), run the rest")
    return p


def main(argv=None) -> int:
    from zenav.common.scenario.load import builtin_names, load

    args = parser().parse_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    try:
        if args.seeds < 1:
            raise ZenavError(f"--seeds {args.seeds}: expected a whole number >= 1")
        bad = [m for m in modes if m not in DRIVE_MODES]
        if bad or not modes:
            raise ZenavError(f"--modes: expected some of {', '.join(DRIVE_MODES)}, got {args.modes!r}")
        variants = args.variant if args.variant is not None else (
            ["high_noise"] if args.scenario == "study" and "high_noise" in builtin_names() else [])
        base = {name: load(name).seed for name in [args.scenario, *variants]}
    except ZenavError as exc:
        print(f"zenav compare: {exc}", file=sys.stderr)
        return 2
    out = (args.out or REPO / "recordings" / f"compare-{Path(args.scenario).stem}").resolve()
    out.mkdir(parents=True, exist_ok=True)
    total, n = len(base) * len(modes) * args.seeds, 0
    collected: dict[str, dict[str, list[dict]]] = {}
    missing = []
    for name, seed0 in base.items():
        collected[name] = {}
        for mode in modes:
            collected[name][mode] = []
            for seed in range(seed0, seed0 + args.seeds):
                n += 1
                run_dir = run_scenario(name, mode, seed, out, args.set, f"[{n}/{total}]", args.reuse)
                if (run_dir / "summary.json").exists():
                    collected[name][mode].append(read_finished_run(run_dir))
                else:
                    missing.append(str(run_dir))
            if not collected[name][mode]:
                del collected[name][mode]
    labels = {name: Path(name).stem for name in collected}
    result = {"scenario": labels[args.scenario], "seeds": list(range(base[args.scenario], base[args.scenario] + args.seeds)),
              "modes": modes, "missing_runs": missing,
              "definitions": DEFINITIONS,
              "scenarios": {}, "runs": {}}
    pictures = []
    for name, runs in collected.items():
        if not runs:
            continue
        result["scenarios"][labels[name]] = compare_scenario(runs)
        result["runs"][labels[name]] = {mode: [str(out / labels[name] / f"{mode}-s{r['summary']['seed']}") for r in rs]
                                        for mode, rs in runs.items()}
        pictures += figures(labels[name], runs, out)
    if result["scenarios"]:
        pictures.append(bar_figure(result["scenarios"], out))
    (out / "compare.json").write_text(json.dumps(result, indent=2))
    write_report(result, out, pictures)
    print(f"report: {out / 'report.md'} (and report.html, compare.json)")
    for line in tables_md(result["scenario"], result["scenarios"].get(result["scenario"], {"table1": {}, "table2": {}})):
        print(line)
    return 1 if missing else 0


if __name__ == "__main__":
    raise SystemExit(main())
